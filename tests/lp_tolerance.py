"""What the limit LP's solver guarantees, for tests that compare its results (not a test module).

An LP optimum is unique only up to the solver's tolerances: HiGHS (scipy's ``linprog(method="highs")``,
which :func:`tools.design.causal_limit.solve_limit` calls with scipy's defaults) stops when every
row and bound holds to its primal feasibility tolerance and every reduced cost to its dual
feasibility tolerance, both 1e-7. Two machines (another CPU's vector instructions, another BLAS
thread count, another scipy within the allowed range) may return optima that differ by that much
in any row, and by far more in a decision variable where the objective is flat (a near-degenerate
optimum: the shipped feed-forward tables differ by ~3e-6 between two CPUs with the same scipy).
So a test compares what a solution is for (the undershoot it reaches, the band it settles into, the
limits it meets, the objective it attains), never the decision vector, and at these tolerances.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

HIGHS_FEASIBILITY_TOL = 1e-7
"""HiGHS's primal and dual feasibility tolerance as scipy passes it (``primal_feasibility_tolerance``,
``dual_feasibility_tolerance``): how far a row, a bound or an optimality condition of a solution
may be off."""


def output_tolerance(ad: NDArray[np.float64], c: NDArray[np.float64], horizon: int = 20_000) -> float:
    """How far an output re-simulated from a solution's inputs may be from the LP's own output.

    The LP holds each dynamic equality ``x_(k+1) = A x_k + B u_k`` only to
    :data:`HIGHS_FEASIBILITY_TOL` per row; re-simulating the inputs through the model sums those
    residuals through the model's memory, so the output may differ by up to
    ``tol * sum_k ||C A^k||_1`` (the model's own amplification, ~1e3 for thesis-roll at 0.1 s: its
    spiral-like pole is slow and the canonical-form states are large).
    """
    m = np.eye(ad.shape[0])
    gain = 0.0
    for _ in range(horizon):
        row = np.abs(np.asarray(c).ravel() @ m).sum()
        gain += row
        if row < 1e-12 * gain:
            break
        m = ad @ m
    return HIGHS_FEASIBILITY_TOL * max(gain, 1.0)
