"""Identification from real plant flights (plantsim process, UDP, lockstep): excitation in, model out.

Oracles: the plant's own model (a model file, thesis-roll, f16-lateral): the identified model is within
2 dB and 15 deg of it over 0.2-5 rad/s (the issue's target for the third-order model with 0.05 deg
sensor noise and a 40 s 3-2-1-1).
"""

from __future__ import annotations

import json

import pytest
from excite_flight import excite_flight

from companion.excitation import Excitation
from protocol.modelfile import parse_model_text
from tools.identify.cli import main

THIRD = 'name = "third"\n[transfer_function]\nnum = [4.0, 6.0]\nden = [1.0, 1.7, 4.6, 2.0]\n'


@pytest.mark.parametrize(
    "model, amplitude_deg, seconds, order",
    [("third", 3.0, 40.0, 3), ("thesis-roll", 2.0, 60.0, 4), ("f16-lateral", 0.5, 60.0, 4)],
)
def test_model_recovered_from_its_own_3211_flight(tmp_path, capsys, model, amplitude_deg, seconds, order) -> None:
    if model == "third":
        (tmp_path / "third.toml").write_text(THIRD)
        model = str(tmp_path / "third.toml")
    e = Excitation("3211", amplitude_deg, duration_s=seconds)
    flight = str(tmp_path / "f.mcap")
    n = excite_flight(flight, e.value_deg, seconds, "--model", model, "--noise-deg", "0.05", "--seed", "3",
                      model=model)
    assert n >= 50 * seconds
    out = tmp_path / "m.toml"
    assert main([flight, "--out", str(out), "--truth", model, "--json", "--no-plot"]) == 0
    body = json.loads(capsys.readouterr().out)
    assert body["order"] == order  # chosen by held-out VAF
    assert body["truth"]["max_gain_error_db"] < 2.0
    assert body["truth"]["max_phase_error_deg"] < 15.0
    assert body["vaf_validation_pct"] > 99.0
    assert parse_model_text(out.read_text()).name.startswith("identified-")
