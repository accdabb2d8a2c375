"""FFC (thesis section 4.3-4.4): the split, the thesis's numbers, and the trap on the true roll."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.analysis import step_metrics
from tools.design.ffc import (
    THESIS_FFC,
    FFCSplit,
    ffc_closed_form,
    ffc_controller_tfs,
    ffc_loop,
    ffc_split,
    ffc_true_roll_dc,
    thesis_printed_split,
)
from tools.design.models import roll_tf
from tools.design.pi import THESIS_PI, pi_tf

POLE_ZERO_TOL = 1e-3
STEP_TOL = 0.03
W = np.geomspace(1e-3, 1e3, 400)

# A second plant, not the thesis's: one RHP zero (at 1), an LHP zero, a complex pair.
SECOND = ct.tf(np.polymul([2.0, -2.0], [1.0, 3.0]), np.polymul(np.polymul([1.0, 0.5], [1.0, 0.8, 4.0]), [1.0, 2.0]))


def _fr(sys: ct.TransferFunction) -> np.ndarray:
    return np.asarray(sys(1j * W), dtype=complex).ravel()


@pytest.fixture(scope="module")
def g() -> ct.TransferFunction:
    return roll_tf("thesis-roll")


@pytest.fixture(scope="module")
def split(g: ct.TransferFunction) -> FFCSplit:
    return ffc_split(g)


@pytest.mark.parametrize("case", ["thesis", "second"])
def test_split_properties(case: str) -> None:
    if case == "thesis":
        plant, a, b = roll_tf("thesis-roll"), (5.0, 1.0), (6.0, 10.0)
    else:
        plant, a, b = SECOND, (2.0,), (8.0,)
    s = ffc_split(plant, a, b)
    # G Gc = G1 G2 exactly: frequency responses and coefficients.
    np.testing.assert_allclose(_fr(s.g1) * _fr(s.g2), _fr(plant) * _fr(s.gc), rtol=1e-9)
    np.testing.assert_allclose(np.polymul(s.g1_num, s.g2_num), np.polymul(plant.num[0][0], s.gc_num), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.polymul(s.g1_den, s.g2_den), np.polymul(plant.den[0][0], s.gc_den), rtol=1e-9, atol=1e-12)
    # G1 minimum phase, G2 carries every RHP zero of the plant (and no other zero).
    assert np.all(np.real(np.roots(s.g1_num)) < 0)
    rhp = sorted(z.real for z in plant.zeros() if z.real >= 0)
    np.testing.assert_allclose(sorted(np.roots(s.g2_num).real), rhp, rtol=1e-9)
    assert len(np.roots(s.g2_num)) == len(rhp) >= 1
    # G1 carries the plant's complex poles, G2 the real ones and Gc's.
    assert np.all(np.abs(np.imag(np.roots(s.g1_den))) > 0)


def test_thesis_split_matches_eq_4_4_5_and_4_4_6(split: FFCSplit) -> None:
    # eq. 4.4.5: G1 = 1.202 (s+2.208)(s+5)(s+1)/(s^2+0.7859 s+4.199);
    # eq. 4.4.6: G2 = (s-2.085)(s-0.2499)/((s+0.06798)(s+0.6971)(s+6)(s+10)).
    assert split.g1_num[0] == pytest.approx(1.202)
    np.testing.assert_allclose(split.g1_den, [1, 0.7859, 4.199], atol=POLE_ZERO_TOL)
    np.testing.assert_allclose(np.sort(np.roots(split.g2_num).real), [0.2499, 2.085], atol=POLE_ZERO_TOL)
    np.testing.assert_allclose(np.sort(np.roots(split.g2_den).real), [-10, -6, -0.6971, -0.06798], atol=POLE_ZERO_TOL)
    # G1's plant zero is -2.0278; the printed 2.208 is a transposed 2.028 (erratum).
    z1 = np.sort(np.roots(split.g1_num).real)
    np.testing.assert_allclose(z1, [-5, -2.0278, -1], atol=POLE_ZERO_TOL)
    assert len(split.g1_num) - len(split.g1_den) == 1, "G1 is improper: 3 zeros, 2 poles"


@pytest.mark.parametrize("which", ["exact", "printed"])
def test_zeros_of_G2_plus_L_eq_4_4_8(which: str, split: FFCSplit) -> None:
    # eq. 4.4.8: with L = 1 the zeros of G2 + L are -9.626, -6.438, -0.6126, -0.08862.
    s = split if which == "exact" else thesis_printed_split()
    z = (s.g2 + 1.0).zeros()
    np.testing.assert_allclose(np.sort(z.real), [-9.626, -6.438, -0.6126, -0.08862], atol=POLE_ZERO_TOL)
    assert np.all(np.abs(z.imag) < 1e-9)


@pytest.mark.parametrize("which, settling_min", [("printed", 0.9887), ("exact", 0.9877)])
def test_augmented_output_table_4_4_1(which: str, settling_min: float, split: FFCSplit) -> None:
    # Table 4.4.1 (L = 100): settling min 0.9886, overshoot 1.3e-12, undershoot 0, and a
    # "rise time" of 3e-13 s that is direct feed-through, not speed. docs/design.md section 4:
    # python-control gives 0.9887 with the printed G1, G2; the exact split gives 0.9877.
    s = thesis_printed_split() if which == "printed" else split
    loop = ffc_loop(pi_tf(THESIS_PI), s, THESIS_FFC["L"])
    info = step_metrics(loop)
    assert info["SettlingMin"] == pytest.approx(0.9886, rel=STEP_TOL)
    assert info["SettlingMin"] == pytest.approx(settling_min, abs=5e-4)
    assert info["Undershoot"] == 0.0
    assert info["Overshoot"] < 1e-2
    assert info["RiseTime"] == pytest.approx(0.0, abs=1e-9)
    d = np.asarray(ct.ss(loop).D).item()
    assert d > 0.98, "the augmented output jumps at t = 0: direct feed-through"


def test_closed_form_equals_block_diagram_on_true_roll(g: ct.TransferFunction, split: FFCSplit) -> None:
    # Block diagram (Figure 4.4.1): v = C (r - y - w), u = Gc v, y = G u, w = L G1 v.
    c = pi_tf(THESIS_PI)
    L = THESIS_FFC["L"]
    t_bd = g * split.gc * c / (1 + c * g * split.gc + L * c * split.g1)
    k_u, k_w = ffc_controller_tfs(c, split, L)
    t_cf = ct.feedback(k_u * g, 1)
    np.testing.assert_allclose(_fr(t_cf), _fr(t_bd), rtol=1e-7, atol=1e-12)
    t = np.linspace(0, 200, 2001)
    y_cf = ct.step_response(t_cf, T=t).outputs.ravel()
    y_bd = ct.step_response(ct.minreal(t_bd, verbose=False), T=t).outputs.ravel()
    np.testing.assert_allclose(y_cf, y_bd, atol=1e-7)
    # The augmented output: y + w = feedback(C G1 (G2 + L), 1) when G Gc = G1 G2.
    aug = t_cf + k_w * ct.feedback(1, k_u * g)
    np.testing.assert_allclose(_fr(aug), _fr(ffc_loop(c, split, L)), rtol=1e-7, atol=1e-12)


def test_closed_form_is_proper_although_G1_is_not(split: FFCSplit) -> None:
    cf = ffc_closed_form([0.223, 0.0143], [1, 0], split, 100.0)
    assert len(cf["u"]) < len(cf["den"]), "u strictly proper"
    assert len(cf["w"]) == len(cf["den"]), "w biproper"
    assert len(cf["v"]) < len(cf["den"])
    assert len(cf["den"]) - 1 == 6


@pytest.mark.parametrize("L, printed, exact", [(100.0, 0.0017, 0.00183), (1.0, 0.14, 0.155)])
def test_the_trap_true_roll_does_not_track(g: ct.TransferFunction, split: FFCSplit, L: float, printed: float,
                                           exact: float) -> None:
    # docs/design.md section 4: the loop's output is the augmented signal; on the true roll the
    # controller K = Gc C / (1 + L C G1) has a finite DC gain and a unit step settles at
    # 0.0017 (L = 100) / 0.14 (L = 1). Those numbers come from the printed G1 (2.208);
    # with the exact split it is G2(0) / (L + G2(0)) = 0.00183 / 0.155.
    c = pi_tf(THESIS_PI)
    for s, want, tol in ((thesis_printed_split(), printed, 0.05), (split, exact, 0.01)):
        k_u, _ = ffc_controller_tfs(c, s, L)
        assert np.isfinite(k_u.dcgain()), "the integrator is cancelled"
        t_true = ct.feedback(k_u * g, 1)
        assert np.all(t_true.poles().real < 0)
        assert t_true.dcgain() == pytest.approx(want, rel=tol)
    assert ct.feedback(ffc_controller_tfs(c, split, L)[0] * g, 1).dcgain() == pytest.approx(
        ffc_true_roll_dc(split, L), rel=1e-9)
    t = np.linspace(0, 400, 4001)
    y = ct.step_response(ct.feedback(ffc_controller_tfs(c, split, L)[0] * g, 1), T=t).outputs.ravel()
    assert y[-1] == pytest.approx(ffc_true_roll_dc(split, L), rel=0.02)


def test_second_plant_closed_form_matches_block_diagram() -> None:
    s = ffc_split(SECOND, (2.0,), (8.0,))
    c = ct.tf([0.1, 0.02], [1, 0])
    L = 10.0
    t_bd = SECOND * s.gc * c / (1 + c * SECOND * s.gc + L * c * s.g1)
    k_u, _ = ffc_controller_tfs(c, s, L)
    np.testing.assert_allclose(_fr(ct.feedback(k_u * SECOND, 1)), _fr(t_bd), rtol=1e-7, atol=1e-12)
    assert ffc_true_roll_dc(s, L) == pytest.approx(ct.feedback(k_u * SECOND, 1).dcgain(), rel=1e-9)


def test_gc_needs_pairs() -> None:
    with pytest.raises(ValueError, match="as many zeros as poles"):
        ffc_split(SECOND, (1.0, 2.0), (3.0,))
