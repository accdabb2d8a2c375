"""How the controller resumes after a link failsafe, offline: the plant, controllers and envelope of the flight.

A lockstep plant that stalls stands still through the failsafe (nothing advances its clock); when
its ATTITUDE comes back the companion re-engages automatically and the reference goes on from
where it stopped (companion.pilot). The controller resumes as it stopped too: that is the loop
uninterrupted, so on the nominal plant it never trips the protection. The two resets it replaces
are flown here for the record: to the aileron's last position (bumpless, as at a first engagement)
the integrator holds the middle of a transient and the roll runs past the reference; to the
aileron that holds the reference on the model, r / G(0), the PI integrates on top of it while the
roll rises and overshoots as much. Both trip the envelope's wrong-way check on the nominal plant.
The end-to-end flight is tests/test_logs_e2e.py::test_replay_across_a_failsafe_and_re_engagement.
"""

from __future__ import annotations

import math

import pytest

from companion.controller import ControllerKind, ControllerSpec, build_controller
from companion.design.models import Model
from companion.envelope import Envelope, EnvelopeLimits
from companion.pilot import _plant_dc
from plantsim.dynamics import Simulation, SimulationConfig

DT = 0.02
LIMIT = math.radians(21.5)
AMP = math.radians(30.0)
STALLS_S = (1.4, 3.0, 8.0)  # into the step's rise, its undershoot's recovery, near settling


def _reference(t: float) -> float:
    return AMP if t >= 1.0 else 0.0  # the companion's default: a 30 deg step 1 s after engaging


def _fly(kind: ControllerKind, stall_s: float, resume: str, t_end_s: float = 30.0) -> str | None:
    """A flight whose link fails at ``stall_s``; the breach that released it, or None."""
    sign, inv_dc = _plant_dc(Model.THESIS_ROLL)
    sim = Simulation(SimulationConfig(), seed=0)
    ctl = build_controller(ControllerSpec(kind), DT, u_limit_rad=LIMIT)
    env = Envelope(EnvelopeLimits(), plant_sign=sign, plant_inv_dc_gain=inv_dc)
    ctl.reset(0.0)
    env.reset(0.0, 0.0)
    obs = sim.step(0.0, 0.0, DT)
    for k in range(int(round(t_end_s / DT))):
        t = k * DT
        r = _reference(t)
        if k == int(round(stall_s / DT)):  # re-engaged: the plant stood still meanwhile
            if resume == "last aileron":
                ctl.reset(obs.aileron_rad)
            elif resume == "r / G(0)":
                ctl.reset(r * inv_dc)
            env.reset(t, obs.aileron_rad / LIMIT)
        s = ctl.step(r, obs.roll_measured_rad)
        b = env.step(t, roll_rad=obs.roll_rad, rollspeed_rad_s=obs.rollspeed_rad_s, error_rad=r - obs.roll_rad,
                     u_rad=s.u_rad, saturated=bool(s.terms["saturated"]), u_norm=s.u_rad / LIMIT)
        b = b or env.servo(t, obs.aileron_rad / LIMIT)
        if b is not None:
            return f"{b.check.value} at {t:.1f} s"
        obs = sim.step(s.u_rad, 0.0, DT)
    return None


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_the_resumed_controller_never_trips_on_the_nominal_plant(kind: ControllerKind) -> None:
    assert [_fly(kind, ts, "as it stopped") for ts in STALLS_S] == [None] * len(STALLS_S)


@pytest.mark.parametrize("resume", ["last aileron", "r / G(0)"])
def test_a_reset_at_the_re_engagement_trips_the_pi(resume: str) -> None:
    trips = [_fly(ControllerKind.PI, ts, resume) for ts in STALLS_S[:2]]
    assert all(t is not None and t.startswith("wrong_way") for t in trips), trips
