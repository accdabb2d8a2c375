"""Models: the thesis's roll loop and the F-16 lateral state space against the thesis's printed numbers."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from companion.design.models import (
    AILERON_LIMIT_DEG,
    AILERON_RATE_LIMIT_DEG_S,
    AILERON_TIME_CONSTANT_S,
    Model,
)
from tools.design.models import (
    aileron_actuator_tf,
    f16_lateral_ss,
    f16_lateral_tfs,
    f16_roll_tf,
    noise_tf,
    roll_tf,
    thesis_roll_tf,
)

POLE_ZERO_TOL = 1e-3  # thesis prints 4 significant digits


def _sorted(x: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.asarray(x, dtype=complex))


def test_thesis_roll_poles_zeros_dc_gain() -> None:
    # Source: thesis eq. 2.3.10 (poles), section 4.3 (zeros 2.085, 0.2499), docs/design.md section 3.
    g = thesis_roll_tf()
    np.testing.assert_allclose(
        _sorted(g.poles()), _sorted([-0.3930 + 2.0113j, -0.3930 - 2.0113j, -0.6970, -0.0680]), atol=POLE_ZERO_TOL
    )
    np.testing.assert_allclose(_sorted(g.zeros()), _sorted([-2.0278, 0.2497, 2.0846]), atol=POLE_ZERO_TOL)
    assert g.dcgain() == pytest.approx(6.374, abs=1e-3)


def test_thesis_roll_open_loop_closed_without_controller_is_unstable() -> None:
    # Source: eq. 2.3.11 (closed loop) and the poles printed under eq. 2.3.12:
    # 0.2312 +- 0.4512j and -1.6007 +- 1.7677j. The printed -1.6007 contradicts eq. 2.3.11
    # itself (the four poles must sum to -2.753; with -1.6007 they sum to -2.739): the
    # real part is -1.6077, a transposition like the 2.208 of eq. 4.4.5.
    cl = ct.feedback(thesis_roll_tf(), 1)
    np.testing.assert_allclose(cl.den[0][0], [1, 2.753, 4.48, -1.8, 1.468], atol=2e-2)
    np.testing.assert_allclose(
        _sorted(cl.poles()), _sorted([0.2312 + 0.4512j, 0.2312 - 0.4512j, -1.6077 + 1.7677j, -1.6077 - 1.7677j]),
        atol=POLE_ZERO_TOL,
    )
    assert 2 * (-1.6007 + 0.2312) != pytest.approx(-2.753, abs=1e-2)


def test_erratum_eq_2_3_12_prints_4848_where_closed_loop_has_448() -> None:
    # Erratum (docs/design.md section 4): eq. 2.3.12 copies 4.848 from the open loop; the closed
    # loop's s^2 coefficient is 4.848 - 0.3684 = 4.4796.
    den = ct.feedback(thesis_roll_tf(), 1).den[0][0]
    assert den[2] == pytest.approx(4.4796, abs=1e-4)
    assert abs(den[2] - 4.848) > 0.3


def test_f16_state_space_shape_and_completed_row() -> None:
    sys = f16_lateral_ss()
    assert sys.nstates == 5 and sys.ninputs == 2 and sys.noutputs == 2
    a = np.asarray(sys.A)
    # eq. 2.3.1 prints only 4 entries in row 3; psi_dot = r / cos(theta) with tan(theta) = 0.33976.
    np.testing.assert_array_equal(a[2], [0, 0, 0, 0, 1.0561])
    np.testing.assert_array_equal(a[1], [0, 0, 0, 1, 0.33976])
    assert 1.0 / math.cos(math.atan(0.33976)) == pytest.approx(1.0561, abs=1e-4)
    assert not np.any(a[:, 2]), "psi feeds nothing back"


# Thesis eq. 2.3.5-2.3.8 as printed. The denominators computed from A are
# s^4 + 1.5693 s^3 + 4.8747 s^2 + 3.2270 s + 0.1953: within 2 % of the printed
# 1.551 / 4.848 / 3.25 / 0.199, so the thesis's polynomials came from a slightly different
# model than its printed A. The leading coefficients (C B, independent of A) agree to 1e-3.
PRINTED = {
    "p/aileron": [-5.911, -2.393, -6.952, 0.3628],
    "r/aileron": [-0.1222, -0.1403, -2.338, -1.068],
    "p/rudder": [1.202, -0.3684, -5.064, 0.2685],
    "r/rudder": [-0.6139, -0.7769, -1.784, -0.7901],
}
PRINTED_DEN = [1, 1.551, 4.848, 3.25, 0.199]


@pytest.mark.parametrize("key", list(PRINTED))
def test_f16_transfer_functions_against_eq_2_3_5_to_2_3_8(key: str) -> None:
    tfs = f16_lateral_tfs()
    num = tfs[key].num[0][0]
    den = tfs[key].den[0][0]
    printed = PRINTED[key]
    assert len(num) == 4 and len(den) == 5, "psi's pole at 0 is gone"
    assert num[0] == pytest.approx(printed[0], abs=1e-3)  # C B: exact
    # The other coefficients: within 7 % (p/rudder s^2: 0.3464 vs 0.3684 is the largest gap).
    np.testing.assert_allclose(num[1:3], printed[1:3], rtol=0.07)
    np.testing.assert_allclose(den, PRINTED_DEN, rtol=0.02)
    np.testing.assert_allclose(den, [1, 1.5693, 4.8747, 3.2270, 0.1953], atol=1e-4)


def test_thesis_G_is_numerically_p_over_rudder_not_roll_over_aileron() -> None:
    # docs/design.md section 3: the thesis's roll-loop G has p/rudder's numerator (1.2025 s^3
    # - 0.3464 s^2 - 5.0698 s + 0.2634 from A, B); its constant is 1.2685 in the script
    # and 0.2685 in eq. 2.3.7. Roll/aileron of the same model is quite different.
    pr = f16_lateral_tfs()["p/rudder"].num[0][0]
    np.testing.assert_allclose(pr, [1.2025, -0.3464, -5.0698, 0.2634], atol=1e-4)
    g = thesis_roll_tf().num[0][0]
    np.testing.assert_allclose(g[:3], pr[:3], rtol=0.07)
    assert g[3] == pytest.approx(1.2685) and g[3] != pytest.approx(pr[3], rel=0.1)
    phi = f16_roll_tf()
    assert len(phi.num[0][0]) == 3, "roll/aileron has 2 zeros, G has 3"


def test_f16_roll_over_aileron_matches_design_notes() -> None:
    # docs/design.md section 3: phi[rad]/aileron[deg] = (-0.1039 s^2 - 0.0445 s - 0.1357) /
    # (s^4 + 1.5693 s^3 + 4.8747 s^2 + 3.227 s + 0.1953), minimum phase (zeros
    # -0.214 +- 1.12j); roll_tf is that times 57.29578 (deg/deg).
    g = roll_tf("f16-lateral")
    np.testing.assert_allclose(g.num[0][0] / 57.29578, [-0.1039, -0.0445, -0.1357], atol=1e-4)
    np.testing.assert_allclose(g.den[0][0], [1, 1.5693, 4.8747, 3.227, 0.1953], atol=1e-4)
    np.testing.assert_allclose(_sorted(g.zeros()), _sorted([-0.2142 + 1.1229j, -0.2142 - 1.1229j]), atol=POLE_ZERO_TOL)
    assert np.all(np.real(g.zeros()) < 0), "minimum phase"
    assert g.dcgain() == pytest.approx(-39.8, abs=0.1), "negative roll gain (~ -40 deg/deg)"


def test_roll_tf_names_and_unknown_model() -> None:
    assert roll_tf("thesis-roll").num[0][0][0] == pytest.approx(1.202)
    assert roll_tf(Model.F16_LATERAL).dcgain() < 0
    with pytest.raises(ValueError, match="f16-lateral"):
        roll_tf("f16")


def test_actuator_and_noise() -> None:
    # Table 2.1.2 (aileron row) and eq. 4.6.1.
    assert (AILERON_LIMIT_DEG, AILERON_RATE_LIMIT_DEG_S, AILERON_TIME_CONSTANT_S) == (21.5, 80.0, 0.0495)
    assert aileron_actuator_tf().poles()[0] == pytest.approx(-1 / 0.0495)
    n = noise_tf()
    assert n.dcgain() == pytest.approx(0.125) and n.poles()[0] == pytest.approx(-4.0)
