"""Identification from real flights: ``companion --excite`` flies plantsim, ``tools identify`` fits the recording.

Oracle: the plant's own model (a model file, thesis-roll, f16-lateral): the identified model is within
2 dB and 15 deg of it over 0.2-5 rad/s (the issue's target for a third-order model with 0.05 deg of
sensor noise and a 40 s 3-2-1-1), with the order chosen by held-out VAF.
"""

from __future__ import annotations

import json

import pytest
from excite_flight import excite_flight
from strict_records import validate_strict

from protocol.modelfile import parse_model_text
from tools.identify.cli import main
from tools.logs.columns import read_columns

THIRD = 'name = "third"\n[transfer_function]\nnum = [4.0, 6.0]\nden = [1.0, 1.7, 4.6, 2.0]\n'


@pytest.mark.parametrize(
    "model, amplitude_deg, seconds, order",
    [("third", 3.0, 40.0, 3), ("thesis-roll", 2.0, 60.0, 4), ("f16-lateral", 0.5, 60.0, 4)],
)
def test_model_recovered_from_its_own_3211_flight(tmp_path, capsys, model, amplitude_deg, seconds, order) -> None:
    if model == "third":
        (tmp_path / "third.toml").write_text(THIRD)
        model = str(tmp_path / "third.toml")
    flight = str(tmp_path / "f.mcap")
    lines = excite_flight(flight, "3211", amplitude_deg, seconds, "--model", model, "--noise-deg", "0.05",
                          "--seed", "3")
    assert any("3211, unit time 1.2 s" in x for x in lines)  # printed as chosen for the band
    out = tmp_path / "m.toml"
    assert main([flight, "--out", str(out), "--truth", model, "--json", "--no-plot", "--choose", "fit"]) == 0
    body = json.loads(capsys.readouterr().out)
    assert body["samples"] >= 50 * seconds
    assert body["order"] == order
    assert body["truth"]["max_gain_error_db"] < 2.0
    assert body["truth"]["max_phase_error_deg"] < 15.0
    assert body["vaf_validation_pct"] > 99.0
    assert parse_model_text(out.read_text()).name == "identified-f"


def test_excitation_is_recorded_and_limited(tmp_path) -> None:
    # (--max-roll-rate: a 30 deg doublet's 21.5 deg aileron step rolls thesis-roll past the
    # envelope's 90 deg/s, which would rightly release it)
    # the excitation is in companion/control (terms), about trim, and the aileron limit applies
    flight = str(tmp_path / "f.mcap")
    excite_flight(flight, "doublet", 30.0, 3.0, "--model", "thesis-roll", companion_args=("--max-roll-rate", "500"))
    ctl = read_columns(flight, decode=["companion/control"]).topic("companion/control")
    e = ctl["terms.excitation_deg"]
    assert set(abs(x) for x in e if x == x) <= {0.0, 30.0}
    assert max(abs(x) for x in ctl["aileron_deg"]) == pytest.approx(21.5)  # --aileron-limit
    assert all(m == "ENGAGED" for m in ctl["mode"])
    keys = validate_strict(flight)  # the excitation's records declare every key too
    assert {"reference_rad", "error_rad", "terms"} <= keys["companion/control"]


def test_bank_limit_ends_the_excitation(tmp_path) -> None:
    flight = str(tmp_path / "f.mcap")
    lines = excite_flight(flight, "3211", 10.0, 40.0, "--model", "thesis-roll",
                          companion_args=("--bank-limit", "20"))
    assert any("beyond the bank limit 20 deg" in x for x in lines), "\n".join(lines)
