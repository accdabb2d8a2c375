"""ATTITUDE as an autopilot sends it: angles wrapped to [-pi, pi], the trim pitch, and rates that agree
with the model's kinematics.

Oracles: MAVLink ATTITUDE angles are in [-pi, pi]; the lateral model's kinematic rows (eq. 2.3.1)
phi_dot = p + 0.33976 r and psi_dot = 1.0561 r are those of a trim pitch theta_e with
tan(theta_e) = 0.33976 and 1 / cos(theta_e) = 1.0561 (both 18.77 deg, 1e-4 apart); thesis-roll is
one transfer function, so its rollspeed is the derivative of its roll output. Central differences
of the reported angles over 20 ms agree with the reported rates to O(dt^2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plantsim.autopilot import Autopilot, AutopilotConfig
from plantsim.dynamics import SimulationConfig
from plantsim.models import F16_LATERAL_A, TRIM_PITCH_RAD, ModelKind
from protocol.codec import Codec
from protocol.mavlink import dialect

IGN = 65535


def flown(model: ModelKind, aileron_pwm: int, seconds: float, rudder_pwm: int = IGN):
    """ATTITUDE every 20 ms and the true (unwrapped) roll and yaw, with a held override."""
    ap = Autopilot(
        AutopilotConfig(
            seed=0, sim=SimulationConfig(model=model), params=(("RC_OVERRIDE_TIME", -1),)
        )
    )
    ap.start(0.0)
    msg = dialect.MAVLink_rc_channels_override_message(
        1, 1, aileron_pwm, IGN, 1500, rudder_pwm, IGN, IGN, IGN, IGN
    )
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(dialect.MAVLink(None, 255, 191))))
    ap.handle(frame.msg, 0.0)
    rows = []
    for k in range(int(round(seconds / 0.02))):
        ap.advance_to((k + 1) * 20_000, 0.0)
        a = ap.attitude()
        o = ap.observation
        rows.append((a.time_boot_ms * 1e-3, a.roll, a.pitch, a.yaw, a.rollspeed, a.yawspeed,
                     o.roll_rad, o.yaw_rad))  # fmt: skip
    return np.array(rows)


def test_angles_wrapped_even_when_the_aeroplane_rolls_over() -> None:
    r = flown(ModelKind.F16_LATERAL, 1100, 40.0)  # full aileron held: the F-16 keeps rolling
    true_roll, true_yaw = r[:, 6], r[:, 7]
    assert np.max(np.abs(true_roll)) > 2.5 * math.pi  # it went round more than once
    for col in (1, 3):
        assert np.all(np.abs(r[:, col]) <= math.pi)
    wrapped = np.angle(np.exp(1j * true_roll))
    assert np.allclose(r[:, 1], wrapped, atol=1e-12)  # the same angle, wrapped
    assert np.allclose(r[:, 3], np.angle(np.exp(1j * true_yaw)), atol=1e-12)


@pytest.mark.parametrize("model", list(ModelKind))
def test_trim_pitch(model: ModelKind) -> None:
    r = flown(model, 1600, 1.0)
    assert np.all(r[:, 2] == pytest.approx(TRIM_PITCH_RAD))
    assert math.tan(TRIM_PITCH_RAD) == pytest.approx(F16_LATERAL_A[1][4], rel=1e-12)
    assert 1.0 / math.cos(TRIM_PITCH_RAD) == pytest.approx(F16_LATERAL_A[2][4], abs=2e-4)
    assert math.degrees(TRIM_PITCH_RAD) == pytest.approx(18.77, abs=0.01)


def test_f16_rates_agree_with_the_kinematics() -> None:
    r = flown(ModelKind.F16_LATERAL, 1580, 10.0, rudder_pwm=1450)  # small, stays near trim
    t, pitch, p, rr = r[:, 0], r[:, 2], r[:, 4], r[:, 5]
    roll, yaw = r[:, 6], r[:, 7]  # unwrapped, to difference them
    dt = t[2:] - t[:-2]
    phi_dot = (roll[2:] - roll[:-2]) / dt
    psi_dot = (yaw[2:] - yaw[:-2]) / dt
    mid = slice(1, -1)
    want_phi = p[mid] + np.tan(pitch[mid]) * rr[mid]
    want_psi = rr[mid] / np.cos(pitch[mid])
    scale_phi, scale_psi = np.max(np.abs(want_phi)), np.max(np.abs(want_psi))
    assert scale_phi > 0.05 and scale_psi > 0.005  # it does roll and yaw
    assert np.max(np.abs(phi_dot - want_phi)) < 0.01 * scale_phi
    assert np.max(np.abs(psi_dot - want_psi)) < 0.01 * scale_psi
    # with pitch 0 (before this change) phi_dot = p would be off by tan(theta) r
    assert np.max(np.abs(phi_dot - p[mid])) > 0.05 * scale_phi


def test_thesis_roll_rate_is_the_derivative_of_its_roll() -> None:
    r = flown(ModelKind.THESIS_ROLL, 1560, 8.0)
    t, p, roll = r[:, 0], r[:, 4], r[:, 6]
    d = (roll[2:] - roll[:-2]) / (t[2:] - t[:-2])
    scale = np.max(np.abs(p))
    assert scale > 0.01
    assert np.max(np.abs(d - p[1:-1])) < 0.01 * scale
    assert np.all(r[:, 5] == 0.0) and np.all(r[:, 3] == 0.0)  # no yaw in a roll-only model
