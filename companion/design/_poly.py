"""Private polynomial helpers (numpy coefficient arrays, highest power first)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["trim", "poly_from_roots", "pad_to", "strip_common_origin_roots"]


def trim(coeffs: ArrayLike, rtol: float = 1e-12) -> NDArray[np.float64]:
    """Drop leading coefficients that are zero to round-off (relative to the largest).

    python-control's ss2tf leaves terms such as 3e-15 s^4 where a coefficient is
    exactly zero in theory; they would otherwise be counted as real zeros at infinity.
    """
    c = np.atleast_1d(np.asarray(coeffs, dtype=float))
    scale = float(np.max(np.abs(c))) if c.size else 0.0
    if scale == 0.0:
        return np.zeros(1)
    nz = np.nonzero(np.abs(c) > rtol * scale)[0]
    return c[nz[0]:].copy()


def poly_from_roots(roots: Sequence[complex], gain: float = 1.0) -> NDArray[np.float64]:
    """Real polynomial ``gain * prod(s - r)``; complex roots must come in conjugate pairs."""
    p = np.poly(np.asarray(list(roots), dtype=complex)) if len(roots) else np.ones(1)
    if np.max(np.abs(np.imag(p))) > 1e-9 * max(1.0, float(np.max(np.abs(p)))):
        raise ValueError(f"roots {list(roots)} do not come in conjugate pairs")
    return gain * np.real(p)


def pad_to(coeffs: ArrayLike, n: int) -> NDArray[np.float64]:
    """Left-pad with zeros to length ``n`` (same polynomial)."""
    c = np.asarray(coeffs, dtype=float)
    if c.size > n:
        raise ValueError(f"polynomial of length {c.size} does not fit in {n}")
    return np.concatenate([np.zeros(n - c.size), c])


def strip_common_origin_roots(
    nums: Sequence[ArrayLike], den: ArrayLike
) -> tuple[list[NDArray[np.float64]], NDArray[np.float64]]:
    """Cancel factors of ``s`` shared exactly by every numerator and the denominator.

    Only roots at the origin are cancelled, and only when the constant terms are exactly
    zero (e.g. a PI with ki = 0): that cancellation is structural, not numerical.
    """
    ns = [np.asarray(n, dtype=float) for n in nums]
    d = np.asarray(den, dtype=float)
    while d.size > 1 and d[-1] == 0.0 and all(n.size > 1 and n[-1] == 0.0 or not n.any() for n in ns):
        d = d[:-1]
        ns = [n[:-1] if n.size > 1 else n for n in ns]
    return ns, d
