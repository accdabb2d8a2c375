"""P and PID variants of Appendix A (pidtune 'P' and 'PID'), by the stated rules: properties, not MATLAB numbers.

The thesis prints no P or PID gains; Figure 3.2.2 shows its PID on top of its PI.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.analysis import loop_margins, step_metrics
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, tune_pi
from tools.design.pid import PIDGains, pid_tf, tune_p, tune_pid


@pytest.fixture(scope="module")
def g() -> ct.TransferFunction:
    return roll_tf("thesis-roll")


def test_pid_tf_forms() -> None:
    assert pid_tf(2.0).num[0][0].tolist() == [2.0]
    np.testing.assert_allclose(pid_tf(0.2, 0.01).num[0][0], [0.2, 0.01])
    c = PIDGains(kp=1.0, ki=0.5, kd=0.2, tf_s=0.02).tf()
    w = np.array([0.1, 1.0, 10.0])
    want = 1.0 + 0.5 / (1j * w) + 0.2 * 1j * w / (0.02 * 1j * w + 1.0)
    np.testing.assert_allclose(np.asarray(c(1j * w)).ravel(), want, rtol=1e-12)


def test_p_rule_is_the_edge_of_60_deg(g: ct.TransferFunction) -> None:
    t = tune_p(g)
    kp = t.gains.kp
    assert t.margins.phase_margin_deg == pytest.approx(60.0, abs=0.05)
    assert np.all(ct.feedback(kp * g, 1).poles().real < 0)
    assert loop_margins(1.02 * kp * g).phase_margin_deg < 60.0, "a little more gain breaks the rule"
    # A P leaves the steady-state error 1 / (1 + kp G(0)) (G(0) = 6.374, docs/design.md section 3).
    info = step_metrics(ct.feedback(kp * g, 1))
    assert info["SteadyStateValue"] == pytest.approx(kp * 6.374 / (1 + kp * 6.374), rel=1e-3)


def test_pid_rule_gives_a_verified_loop_and_no_gain_over_the_pi(g: ct.TransferFunction) -> None:
    t = tune_pid(g)
    c = t.gains
    assert c.kd > 0 and c.tf_s == pytest.approx(c.kd / c.kp / 10)
    assert c.kd / c.kp == pytest.approx(c.kp / c.ki / 4, rel=1e-9), "Td = Ti / 4"
    assert t.margins.phase_margin_deg == pytest.approx(60.0, abs=0.5)
    assert np.all(ct.feedback(c.tf() * g, 1).poles().real < 0)
    assert ct.feedback(c.tf() * g, 1).dcgain() == pytest.approx(1.0)
    # Derivative action buys nothing against the RHP zeros: the best double-zero PID has less
    # integral gain than the PI tuned by the same rule (and than MATLAB's 0.0143), which is
    # why pidtune's PID fell back onto its PI (thesis Figure 3.2.2).
    assert c.ki < tune_pi(g).gains.ki and c.ki < THESIS_PI.ki


def test_negative_gain_plant() -> None:
    g = roll_tf("f16-lateral")
    p = tune_p(g)
    assert p.gains.kp < 0 and p.margins.phase_margin_deg == pytest.approx(60.0, abs=0.05)
    d = tune_pid(g)
    assert d.gains.kp < 0 and d.gains.ki < 0 and d.gains.kd < 0
    assert np.all(ct.feedback(d.gains.tf() * g, 1).poles().real < 0)
