"""Identification: known models from simulated records (with noise), order choice, refusal, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from companion.excitation import Excitation
from protocol.modelfile import parse_model_text
from tools.identify.cli import main
from tools.identify.fit import IdentificationError, identify, simulate

DT = 0.02
# a third-order airframe: DC gain 4 * 1.5 / (0.5 * 4) = 3, a real pole at -0.5, a pair at wn 2, zeta 0.3
NUM3 = np.polymul([4.0], [1.0, 1.5])
DEN3 = np.polymul([1.0, 0.5], [1.0, 1.2, 4.0])


def _band_errors(num, den, tnum, tden):
    w = np.geomspace(0.2, 5.0, 300)
    r = np.polyval(num, 1j * w) / np.polyval(den, 1j * w) / (np.polyval(tnum, 1j * w) / np.polyval(tden, 1j * w))
    return float(np.max(np.abs(20 * np.log10(np.abs(r))))), float(np.max(np.abs(np.degrees(np.angle(r)))))


def test_third_order_from_a_noisy_3211_with_order_chosen_by_validation() -> None:
    # the target: noise 0.05 deg, a 40 s 3-2-1-1, within 2 dB and 15 deg over 0.2-5 rad/s
    e = Excitation("3211", 3.0, duration_s=40.0)
    u = np.array([e.value_deg(k * DT) for k in range(2000)])
    y = simulate(NUM3, DEN3, 0.0495, u, DT) + 0.05 * np.random.default_rng(1).standard_normal(2000)
    ident = identify(u, y, DT, tau_s=0.0495, orders=(1, 2, 3, 4))
    assert ident.best.order == 3
    db, deg = _band_errors(ident.best.num, ident.best.den, NUM3, DEN3)
    assert db < 2.0 and deg < 15.0
    assert ident.best.vaf_validation_pct > 99.0
    assert ident.best.dc_gain == pytest.approx(3.0, rel=0.05)


def test_no_excitation_is_refused_with_a_reason() -> None:
    u = np.zeros(2000)
    y = 0.05 * np.random.default_rng(0).standard_normal(2000)
    with pytest.raises(IdentificationError, match="no excitation"):
        identify(u, y, DT, tau_s=0.0495)


def test_cli_on_a_recorded_closed_loop_flight(tmp_path, capsys) -> None:
    # a synthetic recording of the thesis's G(s) (ZOH, no actuator) flown by a PI: the fit from the
    # recorded aileron and ATTITUDE recovers G (DESIGN: poles -0.393+-2.011j, -0.6971, -0.0680)
    from tools.logs._synthetic import write_synthetic_flight

    flight = tmp_path / "f.mcap"
    write_synthetic_flight(str(flight), duration_s=60.0, reference="square")
    out = tmp_path / "m.toml"
    rc = main([str(flight), "--out", str(out), "--order", "4", "--actuator-lag", "0", "--json", "--truth",
               "thesis-roll"])
    assert rc == 0
    body = json.loads(capsys.readouterr().out)
    assert body["vaf_validation_pct"] > 99.9
    assert body["truth"]["max_gain_error_db"] < 1.0 and body["truth"]["max_phase_error_deg"] < 5.0
    assert body["dc_gain"] == pytest.approx(6.374, rel=0.02)  # DESIGN section 3
    mf = parse_model_text(out.read_text())
    assert mf.actuator.lag_s == 0.0
    assert (tmp_path / "m.png").exists()


def test_cli_refuses_a_flight_without_excitation(tmp_path, capsys) -> None:
    from tools.logs._synthetic import write_synthetic_flight

    flight = tmp_path / "f.mcap"
    write_synthetic_flight(str(flight), duration_s=20.0, amplitude_rad=0.0)
    rc = main([str(flight), "--out", str(tmp_path / "m.toml"), "--json"])
    assert rc == 1
    body = json.loads(capsys.readouterr().out)
    assert body["model"] is None and "no excitation" in body["reason"]
    assert not (tmp_path / "m.toml").exists()


def test_an_unstable_real_pole_is_recovered_when_allowed() -> None:
    # a slow divergence (a spiral mode): 1.5 / ((s - 0.05)(s^2 + 2 s + 4)), order 3; the stable-only fit
    # cannot follow it, the free real pole can (oracle: the pole +0.05 to 10 %)
    num, den = [1.5], np.polymul([1.0, -0.05], [1.0, 2.0, 4.0])
    e = Excitation("doublet", 1.0, duration_s=30.0)
    u = np.array([e.value_deg(k * DT) for k in range(1500)])
    y = simulate(num, den, 0.0, u, DT) + 0.01 * np.random.default_rng(2).standard_normal(1500)
    ident = identify(u, y, DT, tau_s=0.0, order=3, allow_unstable=True)
    real = [p.real for p in ident.best.poles if abs(p.imag) < 1e-9]
    assert max(real) == pytest.approx(0.05, rel=0.1)
    assert ident.best.vaf_validation_pct > 99.0
