"""The thesis's feed-forward compensation (section 4.3): augment, split G Gc = G1 G2, add L.

Block diagram (Figure 4.4.1): ``v = C (r - y_aug)``, aileron ``u = Gc v``, roll
``y = G u = G1 G2 v``, and the compensator's own signal ``w = L G1 v``; the loop the thesis
plots is ``y_aug = y + w = C G1 (G2 + L) e_aug``, i.e. ``feedback(C G1 (G2 + L), 1)``.
Closing the inner ``w`` loop analytically gives one controller on the TRUE error
``e = r - y``::

    u = Gc C / (1 + L C G1) e          w = L G1 C / (1 + L C G1) e

whose DC gain is finite (C's integrator cancels), so the true roll has a steady-state
error: ``y/r -> G2(0) / (L + G2(0))`` (the trap, DESIGN.md section 4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import NDArray

from ._poly import poly_from_roots, trim

__all__ = [
    "FFCSplit",
    "THESIS_FFC",
    "augmentation_tf",
    "ffc_split",
    "thesis_printed_split",
    "ffc_loop",
    "ffc_closed_form",
    "ffc_controller_tfs",
    "ffc_true_roll_dc",
]

THESIS_FFC: dict[str, float] = {"a1": 5.0, "a2": 1.0, "b1": 6.0, "b2": 10.0, "L": 100.0}
"""Section 4.4's Gc zeros a1, a2, poles b1, b2 [rad/s] and L (Table 4.4.1's L = 100)."""


def _is_rhp(z: complex) -> bool:
    # Zeros on the imaginary axis are not minimum phase either: they go to G2.
    return z.real >= -1e-12 * max(1.0, abs(z))


@dataclass(frozen=True)
class FFCSplit:
    """A plant augmented with Gc and split as ``G Gc = G1 G2``.

    Polynomials are numpy coefficient arrays, highest power first.

    Attributes
    ----------
    g1_num, g1_den : ndarray
        G1: the plant's gain, its left-half-plane zeros, Gc's zeros; over the poles chosen
        for G1 (by default the plant's complex poles, as the thesis does). Minimum phase;
        may be improper.
    g2_num, g2_den : ndarray
        G2: every right-half-plane zero of the plant (monic); over the remaining plant
        poles and Gc's poles.
    gc_num, gc_den : ndarray
        Gc = prod(s + a_i) / prod(s + b_i).
    """

    g1_num: NDArray[np.float64]
    g1_den: NDArray[np.float64]
    g2_num: NDArray[np.float64]
    g2_den: NDArray[np.float64]
    gc_num: NDArray[np.float64]
    gc_den: NDArray[np.float64]

    @property
    def g1(self) -> ct.TransferFunction:
        """G1 as a (possibly improper) transfer function."""
        return ct.tf(self.g1_num, self.g1_den)

    @property
    def g2(self) -> ct.TransferFunction:
        """G2 as a transfer function."""
        return ct.tf(self.g2_num, self.g2_den)

    @property
    def gc(self) -> ct.TransferFunction:
        """The augmentation Gc."""
        return ct.tf(self.gc_num, self.gc_den)


def augmentation_tf(a: Sequence[float], b: Sequence[float]) -> ct.TransferFunction:
    """``Gc(s) = prod(s + a_i) / prod(s + b_i)`` (eq. 4.3.11 / 4.4.1).

    Parameters
    ----------
    a, b : sequence of float
        Zeros at ``-a_i`` and poles at ``-b_i`` [rad/s]; the same count (Gc biproper,
        Gc(inf) = 1).
    """
    num, den = _gc_polys(a, b)
    return ct.tf(num, den)


def _gc_polys(a: Sequence[float], b: Sequence[float]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if len(a) != len(b):
        raise ValueError(f"Gc needs as many zeros as poles, got a={list(a)} b={list(b)}")
    return poly_from_roots([-x for x in a]), poly_from_roots([-x for x in b])


def ffc_split(
    plant: ct.TransferFunction,
    a: Sequence[float] = (THESIS_FFC["a1"], THESIS_FFC["a2"]),
    b: Sequence[float] = (THESIS_FFC["b1"], THESIS_FFC["b2"]),
    *,
    g1_poles: Sequence[complex] | None = None,
) -> FFCSplit:
    """Augment a SISO plant with Gc and split it into G1 (minimum phase) and G2 (section 4.3).

    Parameters
    ----------
    plant : control.TransferFunction
        SISO plant ``G`` [rad/rad]; typically with right-half-plane zeros.
    a, b : sequence of float
        Gc's zeros ``-a_i`` and poles ``-b_i`` [rad/s] (thesis: one pair per RHP zero).
    g1_poles : sequence of complex, optional
        Plant poles to put in G1. Default: the plant's complex poles, as eq. 4.4.5 does
        (G1 = 1.202 (s+2.028)(s+a1)(s+a2)/(s^2+0.7859 s+4.199)); the rest go to G2.

    Returns
    -------
    FFCSplit
        With ``G Gc = G1 G2`` exactly up to round-off in the roots.
    """
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    gain = num[0] / den[0]
    zeros = np.roots(num) if num.size > 1 else np.zeros(0, dtype=complex)
    poles = np.roots(den) if den.size > 1 else np.zeros(0, dtype=complex)
    rhp = [z for z in zeros if _is_rhp(z)]
    lhp = [z for z in zeros if not _is_rhp(z)]
    if g1_poles is None:
        p1 = [p for p in poles if abs(p.imag) > 1e-12 * max(1.0, abs(p))]
    else:
        p1 = []
        for q in g1_poles:
            i = int(np.argmin(np.abs(poles - q)))
            if abs(poles[i] - q) > 1e-6 * max(1.0, abs(q)):
                raise ValueError(f"{q} is not a pole of the plant (poles {poles})")
            p1.append(poles[i])
    rest = list(poles)
    for q in p1:
        rest.pop(int(np.argmin(np.abs(np.asarray(rest) - q))))
    gc_num, gc_den = _gc_polys(a, b)
    g1_num = np.polymul(poly_from_roots(lhp, gain), gc_num)
    g1_den = poly_from_roots(p1)
    g2_num = poly_from_roots(rhp)
    g2_den = np.polymul(poly_from_roots(rest), gc_den)
    return FFCSplit(g1_num, g1_den, g2_num, g2_den, gc_num, gc_den)


def thesis_printed_split(a1: float = 5.0, a2: float = 1.0, b1: float = 6.0, b2: float = 10.0) -> FFCSplit:
    """G1 and G2 exactly as printed in eq. 4.4.5-4.4.6 (and used in Appendix A).

    ``G1 = 1.202 (s+2.208)(s+a1)(s+a2) / (s^2+0.7859 s+4.199)``,
    ``G2 = (s-2.085)(s-0.2499) / ((s+0.06798)(s+0.6971)(s+b1)(s+b2))``. The plant's
    left-half-plane zero is -2.0278; the printed 2.208 is a transposed 2.028, so
    ``G1 G2 != G Gc`` by about 9 % at DC. The thesis's own numbers (Table 4.4.1, the
    0.0017 true-roll DC gain) come from these parts; :func:`ffc_split` gives the exact ones.
    """
    gc_num, gc_den = _gc_polys((a1, a2), (b1, b2))
    g1_num = np.polymul(1.202 * np.array([1.0, 2.208]), gc_num)
    g1_den = np.array([1.0, 0.7859, 4.199])
    g2_num = poly_from_roots([2.085, 0.2499])
    g2_den = np.polymul(poly_from_roots([-0.06798, -0.6971]), gc_den)
    return FFCSplit(g1_num, g1_den, g2_num, g2_den, gc_num, gc_den)


def ffc_loop(controller: ct.TransferFunction, split: FFCSplit, L: float) -> ct.TransferFunction:
    """The thesis's loop ``feedback(C G1 (G2 + L), 1)``: reference -> AUGMENTED output.

    Parameters
    ----------
    controller : control.TransferFunction
        C(s), e.g. the PI.
    split : FFCSplit
    L : float
        The feed-forward gain [-].

    Returns
    -------
    control.TransferFunction
        ``y_aug / r``; biproper (direct feed-through), so its "rise time" is 0.
    """
    return ct.feedback(controller * split.g1 * (split.g2 + L), 1)


def ffc_closed_form(
    c_num: Sequence[float], c_den: Sequence[float], split: FFCSplit, L: float
) -> dict[str, NDArray[np.float64]]:
    """Closed form of the FFC controller on the true error, as polynomials.

    With ``C = Nc/Dc``, ``G1 = N1/D1``, ``Gc = Na/Db``::

        den = Db (Dc D1 + L Nc N1)
        u = Na Nc D1 / den          (aileron: Gc C / (1 + L C G1))
        w = L N1 Nc Db / den        (augmentation: L G1 C / (1 + L C G1))
        v = Nc D1 Db / den          (the PI's output: C / (1 + L C G1))

    Dc (the integrator) cancels structurally, so no numerical cancellation is needed.
    Both outputs are proper even though G1 is improper: ``deg den`` exceeds ``deg u``
    by ``1 + deg N1 - deg D1 >= 1`` and equals ``deg w``.

    Returns
    -------
    dict
        ``{"den": ..., "u": ..., "w": ..., "v": ...}`` coefficient arrays.
    """
    nc = np.asarray(c_num, dtype=float)
    dc = np.asarray(c_den, dtype=float)
    inner = np.polyadd(np.polymul(dc, split.g1_den), L * np.polymul(nc, split.g1_num))
    den = trim(np.polymul(split.gc_den, inner))
    u = np.polymul(np.polymul(split.gc_num, nc), split.g1_den)
    w = L * np.polymul(np.polymul(split.g1_num, nc), split.gc_den)
    v = np.polymul(np.polymul(nc, split.g1_den), split.gc_den)
    return {"den": den, "u": trim(u), "w": trim(w), "v": trim(v)}


def ffc_controller_tfs(
    controller: ct.TransferFunction, split: FFCSplit, L: float
) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """``(K_u, K_w)``: error -> aileron and error -> augmentation, as transfer functions."""
    cf = ffc_closed_form(controller.num[0][0], controller.den[0][0], split, L)
    return ct.tf(cf["u"], cf["den"]), ct.tf(cf["w"], cf["den"])


def ffc_true_roll_dc(split: FFCSplit, L: float) -> float:
    """Analytic steady state of the TRUE roll for a unit step: ``G2(0) / (L + G2(0))``.

    Holds when ``G Gc = G1 G2`` (K(0) G(0) = Gc(0) G(0) / (L G1(0)) = G2(0) / L).
    """
    g20 = float(np.polyval(split.g2_num, 0.0) / np.polyval(split.g2_den, 0.0))
    return g20 / (L + g20)
