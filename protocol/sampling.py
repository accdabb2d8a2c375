"""The zero-order-hold sampler of a continuous state space: the one used by the plant, the flight and the tools."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

__all__ = ["zoh"]


def zoh(a: ArrayLike, b: ArrayLike, dt_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` with ``u`` held over each period ``dt_s`` [s].

    ``[Ad Bd; 0 I] = expm([A B; 0 0] dt_s)``: exact at the samples for a piecewise-constant
    input, evaluated as ``scipy.signal.cont2discrete`` does (the same numbers, bit for bit).
    ``b`` has shape (n, m).
    """
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    n, m = b_.shape
    em = np.zeros((n + m, n + m))
    em[:n, :n] = a_
    em[:n, n:] = b_
    e = expm(dt_s * em)
    return e[:n, :n].copy(), e[:n, n:].copy()
