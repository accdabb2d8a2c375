"""Private numpy replacements for the two scipy.linalg routines the realisation needs: balancing and the discrete Riccati equation.

Every flight builds its controller with :mod:`companion.design.realise` at start-up; importing
``scipy.linalg`` for these costs each flight process about 0.11 CPU s (numpy alone 0.06 s, one
BLAS thread), for matrices of a few states. Both are checked against scipy's in
``tests/test_design_linalg.py``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["balance_scaling", "solve_discrete_are"]

_RADIX = 2.0
_FACTOR = 0.95
_SFMIN1 = float(np.finfo(float).tiny / np.finfo(float).eps)
_SFMAX1 = 1.0 / _SFMIN1
_SFMIN2 = _SFMIN1 * _RADIX
_SFMAX2 = 1.0 / _SFMIN2
_DARE_MAX_DOUBLINGS = 64
"""Each doubling squares the closed loop's contraction: 64 converge for a spectral radius up to
1 - 1e-17; one that has not converged by then has an eigenvalue on the unit circle."""


def balance_scaling(a: ArrayLike) -> NDArray[np.float64]:
    """The diagonal ``d`` (powers of 2) that balances ``a``: ``diag(d)^-1 a diag(d)`` has rows and
    columns of similar 2-norms.

    LAPACK's ``dgebal`` with ``JOB = 'S'`` (scaling, no permutation; the algorithm of LAPACK 3.12,
    which ``scipy.linalg.matrix_balance(a, permute=False, separate=True)`` calls), line for line: the
    same scaling, checked against scipy's on every realisation the flights build and on random
    companion matrices.

    Raises
    ------
    ValueError
        When ``a`` is not square or not finite.
    """
    m = np.array(a, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"balancing needs a square matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("balancing needs a finite matrix")
    n = m.shape[0]
    scale = np.ones(n)
    noconv = True
    while noconv:
        noconv = False
        for i in range(n):
            c = float(np.linalg.norm(m[:, i]))
            r = float(np.linalg.norm(m[i, :]))
            ca = float(np.abs(m[:, i]).max())
            ra = float(np.abs(m[i, :]).max())
            if c == 0.0 or r == 0.0:
                continue
            g = r / _RADIX
            f = 1.0
            s = c + r
            while c < g and max(f, c, ca) < _SFMAX2 and min(r, g, ra) > _SFMIN2:
                f *= _RADIX
                c *= _RADIX
                ca *= _RADIX
                r /= _RADIX
                g /= _RADIX
                ra /= _RADIX
            g = c / _RADIX
            while g >= r and max(r, ra) < _SFMAX2 and min(f, c, g, ca) > _SFMIN2:
                f /= _RADIX
                c /= _RADIX
                g /= _RADIX
                ca /= _RADIX
                r *= _RADIX
                ra *= _RADIX
            if c + r >= _FACTOR * s:
                continue
            if f < 1.0 and scale[i] < 1.0 and f * scale[i] <= _SFMIN1:
                continue
            if f > 1.0 and scale[i] > 1.0 and scale[i] >= _SFMAX1 / f:
                continue
            scale[i] *= f
            noconv = True
            m[i, :] *= 1.0 / f
            m[:, i] *= f
    return scale


def solve_discrete_are(a: ArrayLike, b: ArrayLike, q: ArrayLike, r: ArrayLike, s: ArrayLike | None = None
                       ) -> NDArray[np.float64]:
    """The stabilising solution ``X`` of the discrete algebraic Riccati equation
    ``X = A'XA - (A'XB + S)(R + B'XB)^-1 (B'XA + S') + Q`` (``scipy.linalg.solve_discrete_are``'s
    equation and arguments).

    By the structured doubling algorithm (Chu, Fan and Lin, Linear Algebra Appl. 396, 2005) on the
    equation without its cross term (``A - B R^-1 S'``, ``Q - S R^-1 S'``): only products and
    solves with ``I + G H`` (``G``, ``H`` symmetric positive semi-definite, so never singular);
    it converges quadratically, at the rate of the closed loop's spectral radius squared each step.

    Raises
    ------
    numpy.linalg.LinAlgError
        When there is no stabilising solution (the doubling does not converge, or the closed loop
        ``A - B K`` has an eigenvalue on or outside the unit circle).
    """
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    r_ = np.asarray(r, dtype=float)
    s_ = np.zeros_like(b_) if s is None else np.asarray(s, dtype=float)
    n = a_.shape[0]
    r_inv_st = np.linalg.solve(r_, s_.T)
    ak = a_ - b_ @ r_inv_st
    hk = np.asarray(q, dtype=float) - s_ @ r_inv_st
    hk = 0.5 * (hk + hk.T)
    gk = b_ @ np.linalg.solve(r_, b_.T)
    gk = 0.5 * (gk + gk.T)
    eye = np.eye(n)
    for _ in range(_DARE_MAX_DOUBLINGS):
        w = eye + gk @ hk
        v_a = np.linalg.solve(w, ak)
        v_g = np.linalg.solve(w, gk)
        h_next = hk + ak.T @ hk @ v_a
        h_next = 0.5 * (h_next + h_next.T)
        gk = gk + ak @ v_g @ ak.T
        gk = 0.5 * (gk + gk.T)
        ak = ak @ v_a
        change = float(np.abs(h_next - hk).max())
        hk = h_next
        if change <= 2.0 * np.finfo(float).eps * float(np.abs(hk).max()):
            break
    else:
        raise np.linalg.LinAlgError(f"the Riccati equation's doubling did not converge in {_DARE_MAX_DOUBLINGS} "
                                    "steps: no stabilising solution (a closed-loop eigenvalue on the unit circle)")
    k = np.linalg.solve(r_ + b_.T @ hk @ b_, b_.T @ hk @ a_ + s_.T)
    radius = float(np.abs(np.linalg.eigvals(a_ - b_ @ k)).max()) if n else 0.0
    if not radius < 1.0:
        raise np.linalg.LinAlgError(f"the Riccati equation has no stabilising solution: closed-loop spectral "
                                    f"radius {radius:.6g} >= 1")
    return hk
