"""The plant's models realise the thesis's transfer functions (poles, zeros, DC gain to 1e-6)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from plantsim.models import F16_LATERAL_A, F16_LATERAL_B, ModelKind, lti_model

TOL = 1e-6

# ss2tf of the f16 model leaves a ~1e-15 leading numerator coefficient where the true one is 0;
# scipy warns about it, and the tests below trim it explicitly.
pytestmark = pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")

# Oracles. thesis-roll: eq. 4.3.9 with Appendix A's constant 1.2685 (docs/design.md section 3).
G_NUM = [1.202, -0.3684, -5.064, 1.2685]
G_DEN = [1.0, 1.551, 4.848, 3.25, 0.199]


def _sorted(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=complex)
    return z[np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)))]


def _siso(kind: ModelKind, out: int, inp: int) -> ct.TransferFunction:
    m = lti_model(kind)
    sys = ct.ss(m.A, m.B[:, inp : inp + 1], m.C[out : out + 1], m.D[out : out + 1, inp : inp + 1])
    return ct.minreal(ct.ss2tf(sys), tol=1e-9, verbose=False)


def test_thesis_roll_matches_eq_4_3_9() -> None:
    m = lti_model("thesis-roll")
    assert m.kind is ModelKind.THESIS_ROLL
    sys = ct.ss(m.A, m.B, m.C, m.D)
    np.testing.assert_allclose(_sorted(sys.poles()), _sorted(np.roots(G_DEN)), atol=TOL)
    np.testing.assert_allclose(_sorted(sys.zeros()), _sorted(np.roots(G_NUM)), atol=TOL)
    assert ct.dcgain(sys) == pytest.approx(1.2685 / 0.199, abs=TOL)
    # printed values, docs/design.md section 3 (to their printed precision)
    np.testing.assert_allclose(
        _sorted(sys.poles()),
        _sorted([-0.393 + 2.011j, -0.393 - 2.011j, -0.6971, -0.0680]),
        atol=1e-3,
    )
    np.testing.assert_allclose(_sorted(sys.zeros()), _sorted([2.0846, 0.2497, -2.0278]), atol=1e-3)
    assert ct.dcgain(sys) == pytest.approx(6.374, abs=1e-3)


def test_thesis_roll_transfer_function_coefficients() -> None:
    g = _siso(ModelKind.THESIS_ROLL, 0, 0)
    num = np.trim_zeros(np.ravel(g.num[0][0]), "f")
    den = np.ravel(g.den[0][0])
    np.testing.assert_allclose(num / den[0], G_NUM, atol=TOL)
    np.testing.assert_allclose(den / den[0], G_DEN, atol=TOL)


def test_f16_lateral_is_eq_2_3_1_with_row_3_completed() -> None:
    m = lti_model("f16-lateral")
    np.testing.assert_array_equal(m.A, np.array(F16_LATERAL_A))
    np.testing.assert_array_equal(m.B, np.array(F16_LATERAL_B))
    assert m.A[2].tolist() == [0.0, 0.0, 0.0, 0.0, 1.0561]  # psi_dot = 1.0561 r
    assert m.A[1].tolist() == [0.0, 0.0, 0.0, 1.0, 0.33976]
    np.testing.assert_allclose(np.diag(m.C), [1, 1, 1, 57.29578, 57.29578])


def test_f16_phi_over_aileron_matches_design_notes() -> None:
    # docs/design.md section 3: phi/aileron = (-0.1039 s^2 - 0.0445 s - 0.1357) /
    # (s^4 + 1.5693 s^3 + 4.8747 s^2 + 3.227 s + 0.1953) after the psi pole at 0 cancels.
    g = _siso(ModelKind.F16_LATERAL, 1, 0)
    num = np.ravel(g.num[0][0])
    den = np.ravel(g.den[0][0])
    num = num[np.argmax(np.abs(num) > 1e-9) :] / den[0]
    den = den / den[0]
    np.testing.assert_allclose(num, [-0.1039, -0.0445, -0.1357], atol=1e-4)
    np.testing.assert_allclose(den, [1, 1.5693, 4.8747, 3.227, 0.1953], atol=1e-4)
    zeros = _sorted(np.roots(num))
    np.testing.assert_allclose(zeros, _sorted([-0.214 + 1.12j, -0.214 - 1.12j]), atol=5e-3)
    assert np.all(zeros.real < 0)  # minimum phase


def test_f16_realisation_against_the_thesis_matrices_to_1e6() -> None:
    # the same transfer function computed independently from the printed A, B (eq. 2.3.1-2.3.2)
    A = np.array(F16_LATERAL_A)
    B = np.array(F16_LATERAL_B)
    ref = ct.ss(A, B[:, :1], np.eye(5)[1:2], 0)
    g = _siso(ModelKind.F16_LATERAL, 1, 0)
    r = ct.minreal(ct.ss2tf(ref), tol=1e-9, verbose=False)
    np.testing.assert_allclose(_sorted(g.poles()), _sorted(r.poles()), atol=TOL)
    np.testing.assert_allclose(_sorted(g.zeros()), _sorted(r.zeros()), atol=TOL)
    assert ct.dcgain(g) == pytest.approx(ct.dcgain(r), abs=TOL)
    assert ct.dcgain(g) == pytest.approx(-0.1357 / 0.1953, rel=1e-3)


def test_f16_p_over_rudder_is_numerically_the_thesis_g() -> None:
    # docs/design.md section 3: p/rudder = 1.2025 s^3 - 0.3464 s^2 - 5.0698 s + 0.2634 (from A, B),
    # the thesis's G(s) apart from its printed constant term.
    g = _siso(ModelKind.F16_LATERAL, 3, 1)
    num = np.ravel(g.num[0][0])
    den = np.ravel(g.den[0][0])
    num = num[np.argmax(np.abs(num) > 1e-9) :] / den[0]
    np.testing.assert_allclose(num, [1.2025, -0.3464, -5.0698, 0.2634], atol=2e-4)


def test_attitude_maps_are_si() -> None:
    m = lti_model("thesis-roll")
    x = np.array([0.0, 0.0, 0.0, 1.0])
    # roll [rad] = C x [deg] * pi/180
    assert float(m.attitude_x[0] @ x) == pytest.approx(np.radians(float(m.C[0] @ x)))
    f = lti_model("f16-lateral")
    assert f.attitude_x[0].tolist() == [0, 1, 0, 0, 0]
    assert f.attitude_x[1].tolist() == [0, 0, 0, 1, 0]


def test_unknown_model_is_refused() -> None:
    with pytest.raises(ValueError):
        lti_model("f22")
