"""The envelope's checks as pure code: synthetic 50 Hz trajectories with known answers."""

from __future__ import annotations

import math

import pytest

from companion.config import CompanionConfig
from companion.envelope import Check, Envelope, EnvelopeLimits
from protocol.errors import ConfigError

DT = 0.02
D = math.radians


def _fly(env, roll_deg, ref_deg=30.0, u_deg=lambda t: 10.0, sat=lambda t: False, rate_deg_s=0.0, t_end=20.0):
    """Feed a trajectory (roll as a function of t [s]) through ``env``; the first breach and its time."""
    env.reset(0.0, 0.0)
    n = int(t_end / DT)
    for k in range(n + 1):
        t = k * DT
        y = roll_deg(t)
        r = ref_deg if t >= 1.0 else 0.0
        b = env.step(t, roll_rad=D(y), rollspeed_rad_s=D(rate_deg_s), error_rad=D(r - y), u_rad=D(u_deg(t)),
                     saturated=sat(t), u_norm=u_deg(t) / 21.5)
        if b is not None:
            return b, t
    return None, None


def _nmp(depth):
    # a step response that first dips by ``depth`` of the 30 deg step for 4 s, then settles at 30 deg
    def y(t):
        if t < 1:
            return 0.0
        if t < 5:
            return -30 * depth * math.sin(math.pi * (t - 1) / 4)
        return 30 * (1 - math.cos(math.pi * min(1.0, (t - 5) / 6))) / 2
    return y


def _overshoot(t):
    # 0 -> 40 deg in 3 s, back to 30 deg in 2 s: a 10 deg (33 %) overshoot of a 30 deg step
    if t < 1:
        return 0.0
    if t < 4:
        return 40 * (t - 1) / 3
    return 40 - 10 * min(1.0, (t - 4) / 2)


def test_nonminimum_phase_dip_of_55_percent_does_not_trip():
    env = Envelope(EnvelopeLimits())
    b, _ = _fly(env, _nmp(0.55))
    assert b is None
    assert env.peaks.worst_excursion_ratio == pytest.approx(0.55, abs=0.05)


def test_overshoot_through_the_reference_does_not_trip():
    # a fast response that overshoots a 30 deg step by 10 deg (33 %): the run beyond the reference is
    # judged against the error it had to correct (30 deg), not against zero
    env = Envelope(EnvelopeLimits())
    b, _ = _fly(env, _overshoot)
    assert b is None and env.peaks.worst_excursion_ratio < 0.5


def test_runaway_trips_at_the_whole_error():
    env = Envelope(EnvelopeLimits())
    b, t = _fly(env, lambda t: 0.0 if t < 1 else -20.0 * (t - 1))  # 20 deg/s the wrong way
    assert b.check is Check.WRONG_WAY_EXCURSION and b.values["excursion_deg"] == pytest.approx(30, abs=2.0)
    assert t == pytest.approx(1 + 30 / 20, abs=0.1)


def test_wrong_way_push_trips_after_its_time():
    env = Envelope(EnvelopeLimits(excursion_ratio=10.0, wrong_way_s=1.0))
    b, t = _fly(env, lambda t: 0.0 if t < 1 else -2.0 * (t - 1), u_deg=lambda t: -10.0)
    assert b.check is Check.WRONG_WAY and 1.0 <= b.values["seconds"] < 1.1


def test_saturation_bank_and_rate():
    env = Envelope(EnvelopeLimits(excursion_ratio=10.0))
    b, t = _fly(env, lambda t: 0.0, sat=lambda t: t >= 2.0)
    assert b.check is Check.SATURATION and t == pytest.approx(7.0, abs=DT * 1.5)
    b, _ = _fly(Envelope(EnvelopeLimits()), lambda t: 61.0 if t > 2 else 0.0, ref_deg=0.0)
    assert b.check is Check.BANK
    b, _ = _fly(Envelope(EnvelopeLimits()), lambda t: 0.0, ref_deg=0.0, rate_deg_s=91.0)
    assert b.check is Check.ROLL_RATE


def test_servo_following_another_controller_half_the_time_trips():
    env = Envelope(EnvelopeLimits())
    env.reset(0.0, 0.0)
    for k in range(int(0.5 / DT)):
        env.step(k * DT, roll_rad=0.0, rollspeed_rad_s=0.0, error_rad=0.0, u_rad=D(5), saturated=False, u_norm=0.25)
    t, tripped = 0.5, None
    for i in range(100):  # 10 Hz reports, every other one at the other controller's -0.5
        t += 0.1
        for k in range(5):
            env.step(t - 0.1 + k * DT, roll_rad=0.0, rollspeed_rad_s=0.0, error_rad=0.0, u_rad=D(5),
                     saturated=False, u_norm=0.25)
        b = env.servo(t, 0.25 if i % 2 else -0.5)
        if b is not None:
            tripped = t - 0.5
            break
    assert b is not None and b.check is Check.SERVO
    # leaky counter, +dt away, -dt/4 following: at a 50 % duty 1 s / (0.5 - 0.125) = 2.67 s
    assert tripped == pytest.approx(2.67, abs=0.25)


def test_following_servo_never_trips():
    env = Envelope(EnvelopeLimits())
    env.reset(0.0, 0.0)
    for k in range(1000):
        u = 0.5 * math.sin(k * DT)
        env.step(k * DT, roll_rad=0.0, rollspeed_rad_s=0.0, error_rad=0.0, u_rad=D(u * 21.5), saturated=False, u_norm=u)
        if k % 5 == 0:
            assert env.servo(k * DT, 0.5 * math.sin(k * DT - 0.05)) is None


@pytest.mark.parametrize(("kw", "flag"), [
    ({"max_bank_rad": D(40)}, "--max-bank"),  # not above --bank-limit 45
    ({"max_roll_rate_rad_s": math.nan}, "--max-roll-rate"),
    ({"wrong_way_s": 0.0}, "--wrong-way-time"),
    ({"saturation_s": -1.0}, "--saturation-time"),
    ({"servo_tolerance": 0.0}, "--servo-tolerance"),
    ({"servo_s": math.inf}, "--servo-time"),
    ({"max_excursion": 0.0}, "--max-excursion"),
    ({"servo_channel": 17}, "--servo-channel"),
    ({"max_reengagements": -1}, "--max-reengagements"),
])
def test_bad_limits_name_their_option(kw, flag):
    with pytest.raises(ConfigError, match=flag):
        CompanionConfig(**kw)
