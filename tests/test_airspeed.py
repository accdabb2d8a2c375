"""Airspeed: the model file's reference airspeed, the loop's scale, the plant's VFR_HUD and speed profile.

Oracles: ArduPilot's speed scaler (``SCALING_SPEED / airspeed`` within 0.5..2); a model file reads
back what it wrote; the JSBSim plant's VFR_HUD airspeed is the flight model's calibrated airspeed,
and a speed profile moves it toward the speed asked.
"""

from __future__ import annotations

import math

import pytest

from companion.airspeed import airspeed_scale, scaled_step
from companion.control_step import ControlStep
from plantsim.dynamics import SimulationConfig
from protocol.errors import ConfigError
from protocol.modelfile import ModelFileError, dump_model, parse_model_text

TF = 'name = "m"\nairspeed_m_s = 46.3\n[transfer_function]\nnum = [11.0]\nden = [1.0, 4.5, 0.0]\n'


def test_model_file_reference_airspeed_round_trips_and_is_checked() -> None:
    mf = parse_model_text(TF)
    assert mf.airspeed_m_s == 46.3
    assert parse_model_text(dump_model(mf)) == mf
    assert parse_model_text(TF.replace("airspeed_m_s = 46.3\n", "")).airspeed_m_s is None
    with pytest.raises(ModelFileError) as ei:
        parse_model_text(TF.replace("46.3", "-3"))
    assert ei.value.option == "airspeed_m_s"


def test_scale_is_reference_over_measured_within_ardupilot_limits() -> None:
    assert airspeed_scale(46.0, 23.0) == 2.0 and airspeed_scale(46.0, 10.0) == 2.0
    assert airspeed_scale(46.0, 92.0) == 0.5 and airspeed_scale(46.0, 200.0) == 0.5
    assert airspeed_scale(46.0, 46.0 / 0.7) == pytest.approx(0.7)
    assert airspeed_scale(None, 30.0) == 1.0 and airspeed_scale(46.0, None) == 1.0
    assert airspeed_scale(46.0, 1.0) == 1.0  # no measurement (on the ground)
    step = ControlStep(0.2, 0.2, 0.1, math.nan, {"saturated": 0.0, "held": 0.0})
    s = scaled_step(step, 1.5, 0.25)
    assert s.u_rad == 0.25 and s.u_unsat_rad == pytest.approx(0.3) and s.terms["saturated"] == 1.0
    assert scaled_step(step, 0.5, 0.25).u_rad == pytest.approx(0.1)


def test_speed_profile_is_for_a_jsbsim_aircraft_only() -> None:
    with pytest.raises(ConfigError, match="only for a JSBSim aircraft"):
        SimulationConfig(model="thesis-roll", speed_profile=((10.0, 80.0),))
    with pytest.raises(ConfigError, match="increasing"):
        SimulationConfig(model="jsbsim:c172p", speed_profile=((10.0, 80.0), (5.0, 90.0)))


def test_jsbsim_plant_sends_vfr_hud_and_flies_the_speed_profile() -> None:
    pytest.importorskip("jsbsim")
    from plantsim.autopilot import ID_VFR_HUD, Autopilot, AutopilotConfig

    ap = Autopilot(AutopilotConfig(sim=SimulationConfig(model="jsbsim:c172p", speed_profile=((1.0, 110.0),))))
    assert ID_VFR_HUD in ap.sim_streams
    hud = ap.build(ID_VFR_HUD, 0.0)
    assert hud.airspeed == pytest.approx(ap.sim.observation.airspeed_kcas * 0.514444, rel=1e-6)
    v0 = hud.airspeed
    for _ in range(int(20.0 / 0.02)):
        ap.sim.step(0.0, 0.0, 0.02)
    assert ap.build(ID_VFR_HUD, 0.0).airspeed > v0 + 5.0  # toward 110 KCAS from the trimmed 90
    linear = Autopilot(AutopilotConfig(sim=SimulationConfig(model="thesis-roll")))
    assert ID_VFR_HUD not in linear.sim_streams  # a linear model has no airspeed
