"""The thesis's feed-forward compensation (section 4.3): augment, split G Gc = G1 G2, add L.

Block diagram (Figure 4.4.1): ``v = C (r - y_aug)``, aileron ``u = Gc v``, roll
``y = G u = G1 G2 v``, and the compensator's own signal ``w = L G1 v``; the loop the thesis
plots is ``y_aug = y + w = C G1 (G2 + L) e_aug``, i.e. ``feedback(C G1 (G2 + L), 1)``.
Closing the inner ``w`` loop analytically gives one controller on the TRUE error
``e = r - y``::

    u = Gc C / (1 + L C G1) e          w = L G1 C / (1 + L C G1) e

whose DC gain is finite (C's integrator cancels), so the true roll has a steady-state
error: ``y/r -> G2(0) / (L + G2(0))`` (the trap, docs/design.md section 4).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import control as ct
import numpy as np

from companion.design import closed_forms
from companion.design._poly import poly_from_roots
from companion.design.closed_forms import ffc_closed_form, ffc_split_polys
from companion.design.closed_forms import gc_polys as _gc_polys
from companion.design.params import THESIS_FFC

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

@dataclasses.dataclass(frozen=True)
class FFCSplit(closed_forms.FFCSplit):
    """The flight's :class:`companion.design.closed_forms.FFCSplit` with its parts as python-control
    transfer functions (``g1``, ``g2``, ``gc``), for the design math and its tests."""

    @classmethod
    def of(cls, split: closed_forms.FFCSplit) -> FFCSplit:
        """The same split (the polynomials shared, not copied)."""
        return cls(**{f.name: getattr(split, f.name) for f in dataclasses.fields(split)})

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
    return FFCSplit.of(ffc_split_polys(plant.num[0][0], plant.den[0][0], a, b, g1_poles=g1_poles))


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
