"""The undershoot bound of a right-half-plane zero (docs/design.md section 4) and where real loops sit against it."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.analysis import step_metrics
from tools.design.compensators import pi_ffc_true_roll
from tools.design.limits import plant_undershoot_bound, rhp_real_zeros, undershoot_bound
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, pi_tf

Z_SLOW = 0.2497  # docs/design.md section 3: the plant's slow RHP zero [rad/s]


def test_bound_numbers_of_design_md() -> None:
    # docs/design.md section 4: undershoot >= 0.98 / (exp(0.2497 ts) - 1): 15.4 % at 8 s,
    # 5.2 % at 12 s, 1.1 % at 18 s (stated to the printed digit, so 0.05 % absolute).
    got = 100 * undershoot_bound([8.0, 12.0, 18.0], Z_SLOW)
    np.testing.assert_allclose(got, [15.4, 5.2, 1.1], atol=0.05)
    assert undershoot_bound(1.0, 1.0, band=0.0) == pytest.approx(1 / (np.e - 1))
    with pytest.raises(ValueError, match="right-half-plane zero"):
        undershoot_bound(1.0, -0.25)


def test_rhp_zeros_of_the_plant() -> None:
    g = roll_tf("thesis-roll")
    np.testing.assert_allclose(rhp_real_zeros(g), [0.2497, 2.0846], atol=1e-3)  # docs/design.md section 3
    # the binding bound is the slow zero's
    ts = np.array([5.0, 10.0, 20.0])
    np.testing.assert_allclose(plant_undershoot_bound(g, ts), undershoot_bound(ts, rhp_real_zeros(g)[0]))
    assert not np.any(plant_undershoot_bound(roll_tf("f16-lateral"), ts)), "minimum phase: no bound"


@pytest.mark.parametrize("loop", ["thesis-pi", "pi-ffc"])
def test_real_loops_respect_the_bound(loop: str) -> None:
    # A property: every causal stable loop lies above the bound (thesis PI: 35.9 % at 18.1 s,
    # far above the 1.1 % the bound allows there).
    g = roll_tf("thesis-roll")
    t_cl = (ct.feedback(pi_tf(THESIS_PI) * g, 1) if loop == "thesis-pi"
            else pi_ffc_true_roll(0.5, 0.034, g, 0.5))
    info = step_metrics(t_cl)
    assert info["Undershoot"] / 100 > undershoot_bound(info["SettlingTime"], Z_SLOW)
