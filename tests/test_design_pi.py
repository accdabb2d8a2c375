"""PI: the thesis's gains on thesis-roll (Table 3.2.1, margins) and the auto-tuner."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.analysis import loop_margins, step_metrics
from tools.design.models import roll_tf
from tools.design.pi import F16_PI, THESIS_PI, pi_gains, pi_tf, plant_sign, tune_pi

STEP_TOL = 0.03  # time-grid-dependent step info: MATLAB vs python-control
POLE_ZERO_TOL = 1e-3


@pytest.fixture(scope="module")
def loop() -> ct.TransferFunction:
    return pi_tf(THESIS_PI) * roll_tf("thesis-roll")


def test_thesis_pi_step_info_python_control(loop: ct.TransferFunction) -> None:
    # Source: docs/design.md section 4, python-control step_info of feedback(C G, 1):
    # rise 8.26 s, settling 18.14 s, undershoot 35.86 %, settling min 0.901.
    info = step_metrics(ct.feedback(loop, 1))
    assert info["RiseTime"] == pytest.approx(8.26, rel=STEP_TOL)
    assert info["SettlingTime"] == pytest.approx(18.14, rel=STEP_TOL)
    assert info["Undershoot"] == pytest.approx(35.86, rel=STEP_TOL)
    assert info["SettlingMin"] == pytest.approx(0.901, rel=STEP_TOL)
    assert info["Overshoot"] == pytest.approx(0.0, abs=1e-6)


def test_thesis_pi_step_info_matlab_convention_table_3_2_1(loop: ct.TransferFunction) -> None:
    # Source: thesis Table 3.2.1 (rise 8.3899, settling 17.6106, undershoot 35.7232,
    # peak 0.9962). Its Peak < 1 shows MATLAB measured against the last sample of a
    # finite simulation (about 45 s here) rather than the DC gain; with that convention
    # python-control reproduces the table, settling time included (18.14 s otherwise).
    t = np.linspace(0.0, 45.0, 4501)
    y_end = float(ct.step_response(ct.feedback(loop, 1), T=t).outputs.ravel()[-1])
    info = ct.step_info(ct.feedback(loop, 1), T=t, yfinal=y_end)
    assert info["RiseTime"] == pytest.approx(8.3899, rel=STEP_TOL)
    assert info["SettlingTime"] == pytest.approx(17.6106, rel=STEP_TOL)
    assert info["Undershoot"] == pytest.approx(35.7232, rel=STEP_TOL)
    assert info["Peak"] == pytest.approx(0.9962, rel=STEP_TOL)


def test_thesis_pi_margins(loop: ct.TransferFunction) -> None:
    # Source: docs/design.md section 4: phase margin 59.96 deg at 0.102 rad/s, gain margin 2.33.
    m = loop_margins(loop)
    assert m.phase_margin_deg == pytest.approx(59.96, abs=0.05)
    assert m.gain_crossover_rad_s == pytest.approx(0.102, abs=1e-3)
    assert m.gain_margin == pytest.approx(2.33, abs=5e-3)
    # The delay margin is PM / wc: 1.0465 rad / 0.102 rad/s.
    assert m.delay_margin_s == pytest.approx(np.radians(59.96) / 0.102, rel=1e-2)


def test_thesis_pi_closed_loop_poles_eq_4_2_1(loop: ct.TransferFunction) -> None:
    # Source: eq. 4.2.1, closed-loop poles -0.6636 +- 1.8849j, -0.2152 +- 0.1656j, -0.061
    # (denominator s^5 + 1.818 s^4 + 4.783 s^3 + 2.118 s^2 + 0.409 s + 0.01812). MATLAB
    # used pidtune's unrounded gains; with 0.223 / 0.0143 the coefficients agree to 0.3 %.
    cl = ct.feedback(loop, 1)
    np.testing.assert_allclose(cl.den[0][0], [1, 1.818, 4.783, 2.118, 0.409, 0.01812], rtol=3e-3)
    # The printed imaginary part 1.8849 is not a root of the printed polynomial, whose
    # roots are -0.6633 +- 1.8950j, -0.2152 +- 0.1656j, -0.0610: we test against those.
    printed_den_roots = np.roots([1, 1.818, 4.783, 2.118, 0.409, 0.01812])
    assert np.min(np.abs(printed_den_roots - (-0.6636 + 1.8849j))) > 5e-3
    # 2e-3, not 1e-3: MATLAB's loop had pidtune's unrounded gains (see the coefficients).
    np.testing.assert_allclose(np.sort_complex(cl.poles()), np.sort_complex(printed_den_roots), atol=2e-3)
    # Zeros of eq. 4.2.1: the plant's 2.0846, -2.0278, 0.2497 and the PI's -0.0642.
    want_z = [2.0846, -2.0278, 0.2497, -0.0642]
    np.testing.assert_allclose(np.sort_complex(cl.zeros()), np.sort_complex(want_z), atol=POLE_ZERO_TOL)


def test_tuner_on_thesis_roll_lands_near_matlab_pidtune() -> None:
    # MATLAB pidtune (thesis section 3.2): kp 0.223, ki 0.0143 at 0.102 rad/s. The tuner's
    # rule (60 deg PM, max ki) gives kp 0.2239, ki 0.01428 at 0.1023 rad/s: 0.4 % / 0.1 %.
    t = tune_pi(roll_tf("thesis-roll"))
    assert t.gains.kp == pytest.approx(0.223, rel=0.01)
    assert t.gains.ki == pytest.approx(0.0143, rel=0.01)
    assert t.crossover_rad_s == pytest.approx(0.102, rel=0.01)
    assert t.phase_margin_deg == pytest.approx(60.0, abs=0.1)


def test_tuner_on_f16_handles_the_negative_gain() -> None:
    g = roll_tf("f16-lateral")
    assert plant_sign(g) == -1.0
    t = tune_pi(g)
    assert t.gains.kp < 0 and t.gains.ki < 0
    assert t.phase_margin_deg == pytest.approx(60.0, abs=0.5)
    # The stored F16_PI is this result rounded to 4 significant digits.
    assert F16_PI.kp == pytest.approx(t.gains.kp, rel=1e-3)
    assert F16_PI.ki == pytest.approx(t.gains.ki, rel=1e-3)
    cl = ct.feedback(pi_tf(F16_PI) * g, 1)
    assert np.all(cl.poles().real < 0)
    assert cl.dcgain() == pytest.approx(1.0)
    m = loop_margins(pi_tf(F16_PI) * g)
    assert m.phase_margin_deg >= 59.5


def test_tuner_on_a_second_plant_gives_a_verified_loop() -> None:
    # A property, not a number: any plant the tuner accepts gets the phase margin asked for.
    g = ct.tf([-1.0, 1.0], [1.0, 3.0, 2.0])  # RHP zero at 1, poles -1, -2
    t = tune_pi(g, phase_margin_deg=50.0)
    m = loop_margins(pi_tf(t.gains) * g)
    assert m.phase_margin_deg == pytest.approx(50.0, abs=0.5)
    assert np.all(ct.feedback(pi_tf(t.gains) * g, 1).poles().real < 0)


def test_default_gains_per_model() -> None:
    assert pi_gains("thesis-roll") == THESIS_PI
    assert pi_gains("f16-lateral") == F16_PI
    assert pi_tf(1.0, 2.0).num[0][0].tolist() == [1.0, 2.0]
