"""Reference responses of a controller on the plant: the TRUE roll and the augmented output.

The true roll is what the aircraft does (what the plant sends in ATTITUDE); the augmented output
``y + w`` is what a compensated loop feeds back, and what the thesis plotted. Both are built from a
controller's closed form on the true error (:func:`companion.controller.closed_form`'s
``(outputs, den)``), so every kind, with or without a pre-filter, goes through the same formulas.
"""

from __future__ import annotations

from collections.abc import Mapping

import control as ct
import numpy as np
from numpy.typing import NDArray

from .ffc import FFCSplit, ffc_controller_tfs, ffc_loop

__all__ = ["true_roll_tf", "augmented_tf", "ffc_responses"]

Polys = Mapping[str, NDArray[np.float64]]


def true_roll_tf(outputs: Polys, den: NDArray[np.float64], plant: ct.TransferFunction) -> ct.TransferFunction:
    """Reference -> true roll: ``K G / (1 + K G)``, or ``(K + K_r) G / (1 + K G)`` with a pre-filter.

    Parameters
    ----------
    outputs, den
        The controller's closed form on the true error: ``outputs["u"] / den`` is K, and
        ``outputs["u_r"] / den`` the pre-filter's feed-forward path K_r where the kind has one.
    plant
        G(s), aileron -> roll.
    """
    k = ct.tf(outputs["u"], den)
    if "u_r" in outputs:
        return ct.minreal(ct.feedback(plant, k) * (k + ct.tf(outputs["u_r"], den)), verbose=False)
    return ct.feedback(k * plant, 1)


def augmented_tf(outputs: Polys, den: NDArray[np.float64], plant: ct.TransferFunction) -> ct.TransferFunction | None:
    """Reference -> augmented output ``y + w``; None when the controller has no augmentation.

    With ``w = K_w e + K_wr r`` (``K_wr`` only with a pre-filter) and ``e = (1 - T) r``, T the true
    roll's response: ``y + w = T + K_w (1 - T) + K_wr``.
    """
    if "w" not in outputs or not np.any(outputs["w"]):
        return None
    kw = ct.tf(outputs["w"], den)
    t = true_roll_tf(outputs, den, plant)
    aug = t + kw * (1 - t)
    if "w_r" in outputs and np.any(outputs["w_r"]):
        aug = aug + ct.tf(outputs["w_r"], den)
    return ct.minreal(aug, verbose=False)


def ffc_responses(controller: ct.TransferFunction, split: FFCSplit, L: float,
                  plant: ct.TransferFunction) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """The thesis's FFC with controller C, split and gain L: (reference -> augmented output,
    reference -> true roll). The first is the thesis's loop ``feedback(C G1 (G2 + L), 1)``; the
    second ``K_u G / (1 + K_u G)`` with ``K_u = Gc C / (1 + L C G1)``, whose integrator is cancelled."""
    k_u, _ = ffc_controller_tfs(controller, split, L)
    return ffc_loop(controller, split, L), ct.feedback(k_u * plant, 1)
