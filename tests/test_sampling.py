"""The one zero-order-hold sampler against scipy.signal.cont2discrete.

Not to the bit since the exponential is :mod:`protocol.expm`'s (numpy only) rather than scipy's:
to 1e-14 of the largest entry, the exponential's tolerance against scipy's (tests/test_expm.py;
measured here 8e-16 at 0.5 s, 1e-16 at 20 ms).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from protocol.sampling import zoh

RTOL = 1e-14  # of the largest entry: protocol.expm against scipy.linalg.expm


@pytest.mark.parametrize("dt_s", [0.02, 0.001, 0.5])
def test_zoh_is_cont2discrete_s(dt_s):
    rng = np.random.default_rng(7)
    a = rng.standard_normal((4, 4)) - 2.0 * np.eye(4)
    b = rng.standard_normal((4, 2))
    ad, bd, _c, _d, _dt = cont2discrete((a, b, np.eye(4), np.zeros((4, 2))), dt_s, method="zoh")
    got_ad, got_bd = zoh(a, b, dt_s)
    scale = max(np.abs(ad).max(), np.abs(bd).max())
    assert np.abs(got_ad - ad).max() <= RTOL * scale
    assert np.abs(got_bd - bd).max() <= RTOL * scale


def test_an_integrator_holds_the_input_for_the_period():
    # property: x' = u, u held at 1 for T: x(T) = T exactly, Ad = 1
    ad, bd = zoh([[0.0]], [[1.0]], 0.25)
    assert ad[0, 0] == 1.0 and bd[0, 0] == pytest.approx(0.25, rel=1e-15)


def test_a_stack_is_each_system_sampled():
    # a stack is sampled at once, each system as alone (at 20 ms none of these is squared, in the
    # stack or alone): to rounding
    rng = np.random.default_rng(3)
    a = rng.standard_normal((5, 3, 3)) - 2.0 * np.eye(3)
    b = rng.standard_normal((5, 3, 1))
    ad, bd = zoh(a, b, 0.02)
    for k in range(5):
        one_ad, one_bd = zoh(a[k], b[k], 0.02)
        np.testing.assert_allclose(ad[k], one_ad, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(bd[k], one_bd, rtol=1e-13, atol=1e-15)
