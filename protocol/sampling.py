"""The zero-order-hold sampler of a continuous state space (and of a transfer function behind a lag): the one the plant, the flight and the tools use."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.expm import expm

__all__ = ["zoh", "zoh_siso"]


def zoh(a: ArrayLike, b: ArrayLike, dt_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` with ``u`` held over each period ``dt_s`` [s].

    ``[Ad Bd; 0 I] = exp([A B; 0 0] dt_s)``: exact at the samples for a piecewise-constant
    input, the exponential by :func:`protocol.expm.expm` (numpy only; within 1e-14 of the
    largest entry of ``scipy.signal.cont2discrete``'s on the flights' systems). ``a`` has shape
    (..., n, n) and ``b`` (..., n, m): a stack of systems is sampled at once (the design tools'
    batches).
    """
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    n, m = b_.shape[-2:]
    em = np.zeros((*b_.shape[:-2], n + m, n + m))
    em[..., :n, :n] = a_
    em[..., :n, n:] = b_
    e = expm(dt_s * em)
    return e[..., :n, :n].copy(), e[..., :n, n:].copy()


def zoh_siso(num: ArrayLike, den: ArrayLike, dt_s: float, lag_s: float = 0.0
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(Ad, Bd, C)`` of ``num / den`` (strictly proper, highest power first) behind a first-order
    lag of ``lag_s`` [s] (none when 0), sampled by :func:`zoh` at ``dt_s`` [s].

    States: the plant's in controllable canonical form, then the surface deflection (last) when
    there is a lag. ``Bd`` is a vector, ``C`` a row (as a vector).
    """
    num_a = np.asarray(num, float)
    den_a = np.asarray(den, float)
    num_a, den_a = num_a / den_a[0], den_a / den_a[0]
    n = den_a.size - 1
    m = n + (1 if lag_s > 0.0 else 0)
    a = np.zeros((m, m))
    a[0, :n] = -den_a[1:]
    a[1:n, : n - 1] = np.eye(n - 1)
    b = np.zeros((m, 1))
    if lag_s > 0.0:
        a[0, n] = 1.0  # the surface drives the plant's first canonical state
        a[n, n] = -1.0 / lag_s
        b[n, 0] = 1.0 / lag_s
    else:
        b[0, 0] = 1.0
    c = np.zeros(m)
    c[n - num_a.size: n] = num_a
    ad, bd = zoh(a, b, dt_s)
    return ad, bd[:, 0], c
