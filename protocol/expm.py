"""The matrix exponential of a matrix or of a stack of matrices (numpy only): the one the plant, the flight and the tools use.

Written here rather than taken from ``scipy.linalg.expm``: importing ``scipy.linalg`` costs each
flight process about 0.11 CPU s at start-up (numpy alone 0.06 s; measured with one BLAS thread,
``python -X importtime``: scipy.linalg ~110 ms, half of it scipy's array-API layer loading
numpy.testing, numpy.f2py, numpy.ma, email and importlib.metadata), and the flights need one
exponential of a few states each. Stacks are the design tools' case: ``scipy.linalg.expm`` loops
over a stack in Python (~1 ms a matrix; ~12 ms on some small sparse companion-form blocks, scipy
1.17), this evaluates all matrices at once.

Accuracy (``tests/test_expm.py``): against scipy's ``expm`` within 1e-14 of the largest entry on
every matrix the flights exponentiate (measured worst 2.6e-15, 12 ulp), and within 1e-13 of an
extended-precision evaluation on random matrices of 1-norm up to about 50 (measured worst 6e-14,
where scipy's own reaches 9e-13).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["expm"]

_TAYLOR = np.array([1.0 / math.factorial(j) for j in range(19)] + [0.0]).reshape(5, 4)
"""The degree-18 Taylor coefficients of exp, in five blocks of four (Paterson-Stockmeyer in powers of m^4)."""


def expm(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """``exp(m)`` of a square matrix or a stack of them, shape (..., n, n).

    Scaling and squaring with a degree-18 Taylor polynomial. One scaling for the whole stack,
    from the largest 1-norm: ``|m / 2^k| <= 1/2`` bounds the truncation error by
    ``0.5^19 / 19! ~ 1e-23`` relative, so rounding alone is left, a few ulp before the ``k``
    squarings. The polynomial by Paterson-Stockmeyer: blocks in the powers up to ``m^3``, Horner
    in ``m^4``, seven products instead of the seventeen of term after term.
    """
    norm = float(np.max(np.abs(m).sum(axis=-2))) if m.size else 0.0
    k = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    x = m / 2.0**k
    x2 = x @ x
    eye = np.broadcast_to(np.eye(m.shape[-1]), m.shape)
    blocks = np.tensordot(_TAYLOR, np.stack((eye, x, x2, x2 @ x)), axes=1)
    x4 = x2 @ x2
    out: NDArray[np.float64] = blocks[4]
    for q in (3, 2, 1, 0):
        out = out @ x4 + blocks[q]
    for _ in range(k):
        out = out @ out
    return out
