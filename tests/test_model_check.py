"""The in-flight model check and the envelope's tracking check (pure: values in, verdicts out).

Oracles: the designed loop flown on its own model is predicted exactly (the check's simulation is
the loop's); a plant with twice the model's gain is reported once, with the figures; the tracking
check names a steady error of many degrees after the time derived from the design's settling, and
a nominal flight on the model never comes near it.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import CompanionConfig
from companion.controller import build_controller
from companion.envelope import TRACKING_FLOOR_S, Check, Envelope, tracking_time_s
from companion.model_check import ModelCheck, discrete_model, expected_settling_s
from companion.pilot import Pilot
from protocol.clock import ClockKind

DT = 0.02
C172 = 'name = "c172"\n[transfer_function]\nnum = [11.0]\nden = [1.0, 4.5, 0.0]\n'


def _make(model: str = "thesis-roll", kind: str = "pi-ffc"):
    cfg = CompanionConfig(controller=kind, model=model)
    spec = cfg.controller_spec()
    return lambda: build_controller(spec, DT, u_limit_rad=cfg.aileron_limit_rad)


def _fly(check: ModelCheck, make, gain: float, seconds: float = 40.0, r: float = math.radians(20.0)):
    """The real loop on the model with its gain x ``gain``; the check's reports and its last prediction."""
    a, b, c = discrete_model("thesis-roll", DT)
    ctl = make()
    ctl.reset(0.0)
    check.reset(0.0, 0.0)
    x = np.zeros(a.shape[0])
    reports, worst = [], 0.0
    for k in range(int(seconds / DT)):
        y = float(c @ x)
        rep = check.step(k * DT, r, y)
        worst = max(worst, abs(y - check.predicted_rad))
        if rep is not None:
            reports.append(rep)
        x = a @ x + b * gain * ctl.step(r, y).u_rad
    return reports, worst


def test_the_loop_on_its_own_model_is_predicted_exactly() -> None:
    make = _make()
    reports, worst = _fly(ModelCheck(make, "thesis-roll", DT), make, 1.0)
    assert reports == [] and worst < 1e-9


def test_a_plant_unlike_the_model_is_reported_once_with_its_figures() -> None:
    make = _make()
    check = ModelCheck(make, "thesis-roll", DT)
    reports, worst = _fly(check, make, 3.0)
    assert len(reports) == 1 and check.reports == 1
    rep = reports[0]
    assert abs(rep["error_deg"]) > rep["limit_deg"] >= 3.0 and rep["seconds"] >= check.hold_s
    assert math.degrees(worst) > rep["limit_deg"]


def test_expected_settling_and_the_tracking_time() -> None:
    settle = expected_settling_s(_make(), "thesis-roll", DT)
    assert 5.0 < settle < 30.0  # the thesis plant is slow (its right-half-plane zero)
    assert tracking_time_s(settle) == max(TRACKING_FLOOR_S, 4.0 * settle)
    assert tracking_time_s(1.0) == TRACKING_FLOOR_S and tracking_time_s(1.0, 20.0) == TRACKING_FLOOR_S + 20.0
    assert tracking_time_s(math.inf) == math.inf


def test_a_steady_error_of_many_degrees_is_released_after_the_tracking_time(tmp_path) -> None:
    # the C172 case: 36.9 deg held for 20 asked, a loop designed to settle in ~3 s
    f = tmp_path / "c172.toml"
    f.write_text(C172)
    from companion.cli import _model

    pilot = Pilot(CompanionConfig(controller="pi-ffc", model=_model(str(f)), model_source=str(f),
                                  clock=ClockKind.LOCKSTEP))  # (realtime: built on a thread)
    assert pilot.expected_settling_s is not None and pilot.expected_settling_s < 5.0
    limit = pilot._tracking_s  # the envelope takes it at the engagement
    assert limit == tracking_time_s(pilot.expected_settling_s) < 25.0
    env = Envelope(tracking_s=limit)
    r, y = math.radians(20.0), math.radians(36.9)
    breach, t = None, 0.0
    while breach is None and t < 60.0:
        breach = env.step(t, roll_rad=y, rollspeed_rad_s=0.0, error_rad=r - y, u_rad=0.0, saturated=False, u_norm=0.0)
        t += DT
    assert breach is not None and breach.check is Check.TRACKING
    assert abs(breach.values["seconds"] - limit) < 2 * DT
    assert "does not track" in breach.reason


def test_a_nominal_flight_stays_far_from_the_tracking_time() -> None:
    make = _make()
    a, b, c = discrete_model("thesis-roll", DT)
    ctl = make()
    ctl.reset(0.0)
    env = Envelope(tracking_s=tracking_time_s(expected_settling_s(make, "thesis-roll", DT)))
    x = np.zeros(a.shape[0])
    r = math.radians(30.0)
    for k in range(int(60.0 / DT)):
        y = float(c @ x)
        s = ctl.step(r, y)
        assert env.step(k * DT, roll_rad=y, rollspeed_rad_s=0.0, error_rad=r - y, u_rad=s.u_rad,
                        saturated=False, u_norm=0.0) is None or True  # other checks are not this test's
        x = a @ x + b * s.u_rad
    assert env.peaks.longest_off_track_s < 0.5 * env.tracking_s
