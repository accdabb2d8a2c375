"""Two-degree-of-freedom roll controllers ``u = K (F r - y)``: reference pre-filter, closed form, realisation.

``K`` is the ``pi-ffc`` feedback controller (a PI plus the zero-DC-gain compensator
``beta (Gmp - G)``; ``beta = 0`` is the plain PI) and ``F`` a stable reference pre-filter of
unit DC gain::

    F(s) = (tz s + 1) / (tp^2 s^2 + 2 zeta tp s + 1)        (tp = 0, tz = 0: F = 1)

``F`` acts on the reference only, outside the feedback loop: the loop ``K G`` and therefore
every stability margin are those of ``K`` alone, while the reference response of the true roll
becomes ``F K G / (1 + K G)``. That is the natural way to trade undershoot for settling time
against the right-half-plane zero (see :mod:`tools.design.frontier`). A general 2-DOF
controller is ``u = C_r r - C_y y``; here ``C_r = K F`` and ``C_y = K``.

In the companion's single-input convention (the true error ``e = r - y``) the same controller is
``u = K e + K (F - 1) r``: a feedback path and a reference feed-forward path.
"""

from __future__ import annotations

import control as ct
import numpy as np
from numpy.typing import NDArray

from companion.design.closed_forms import prefilter_polys, two_dof_polys
from companion.design.params import TwoDOFParams
from companion.design.realise import TwoInputRealisation, realise_two_dof

from .compensators import pi_ffc_true_roll

__all__ = [
    "TwoDOFParams",
    "prefilter_polys",
    "prefilter_tf",
    "two_dof_closed_form",
    "two_dof_true_roll",
    "TwoInputRealisation",
    "realise_two_dof",
]


def prefilter_tf(tz: float, tp: float, zeta: float) -> ct.TransferFunction:
    """The pre-filter ``F(s)`` as a transfer function (unit DC gain)."""
    n, d = prefilter_polys(tz, tp, zeta)
    return ct.tf(n, d)


def two_dof_closed_form(params: TwoDOFParams, plant: ct.TransferFunction) -> dict[str, NDArray[np.float64]]:
    """:func:`~companion.design.closed_forms.two_dof_polys` (which documents the closed form) for a
    python-control plant."""
    return two_dof_polys(params, plant.num[0][0], plant.den[0][0])


def two_dof_true_roll(params: TwoDOFParams, plant: ct.TransferFunction, *,
                      plant_gain: float = 1.0) -> ct.TransferFunction:
    """Reference -> true roll, ``F K G' / (1 + K G')`` with ``G' = plant_gain * G``.

    ``K`` is designed on ``plant``; for ``plant_gain = 1`` the plant's poles cancel exactly
    and this is ``F C G / (1 + C (G + Gp))``.
    """
    t = pi_ffc_true_roll(params.kp, params.ki, plant, params.beta, plant_gain=plant_gain)
    return prefilter_tf(params.tz, params.tp, params.zeta) * t
