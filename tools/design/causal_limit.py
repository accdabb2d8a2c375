"""The least undershoot any controller can reach for a settling time: a linear program over the aileron.

Every controller, causal or not, ends up producing one aileron command sequence for a given
reference step. So the best any controller can do is the best aileron sequence: with the plant
sampled (zero-order hold at ``dt_s``) behind its actuator, a step of the reference at ``t = 0``
and the plant at rest until the command starts, minimise the undershoot ``U`` such that

- ``y_k >= -U`` at every sample (before the step too, when there is preview),
- ``|y_k - 1| <= band`` for every sample from the settling time ``ts`` on,
- ``|u_k| <= aileron limit`` and the aileron's rate within its limit,
- the plant is at its equilibrium for the final value at the end of the horizon (aileron settled),

all in units of the step (``y`` = roll / step, ``u`` = aileron / step). Without preview the
command may not start before the step (it cannot know of it): that is the causal limit. With a
preview of ``S`` seconds it may start ``S`` seconds before.

The actuator is the linear first-order lag of Table 2.1.2 (0.0495 s) with its deflection limit
(21.5 deg) on the command (the lag never overshoots its command) and its rate limit (80 deg/s) on
the command sequence, ``|u_k - u_(k-1)| <= 80 deg/s dt``. That is the limit. A stricter variant
(``rate_model="surface"``) keeps the lag's own rate within the limit at every instant (with a
command held over a sample, the rate is largest at the start of the sample,
``(u_k - delta_k) / tau``), so that the linear model is exact for the rate-limited actuator: the
feed-forwards that must fly as predicted use it (about 6 % more undershoot).

The LP lower-bounds Middleton's integral bound (:func:`tools.design.limits.undershoot_bound`)
from above: that bound ignores the actuator limits, which bind at short settling times. A
minimum-phase plant has no such limit: the LP returns 0.

scipy's ``linprog`` (HiGHS) solves it; the equality constraints are the state recursion, written
as a sparse matrix (about 7 nonzeros per row), which HiGHS solves in well under a second for a
70 s horizon at 0.1 s. python-control has no such optimiser, hence the LP by hand. No I/O.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.design.models import (
    AILERON_LIMIT_DEG,
    AILERON_RATE_LIMIT_DEG_S,
    AILERON_TIME_CONSTANT_S,
    THESIS_ROLL_DEN,
    THESIS_ROLL_NUM,
)
from protocol.sampling import zoh

__all__ = [
    "LimitProblem",
    "RateModel",
    "LimitSolution",
    "plant_with_actuator",
    "zoh",
    "has_rhp_zero",
    "solve_limit",
    "limit_curve",
    "lp_sampling",
    "problem_at",
    "least_settling_time",
    "times_the_limit",
    "limit_pct_at",
    "against_limit",
    "SETTLING_TIMES_S",
    "THESIS_ROLL_LIMIT_PCT",
]

SETTLING_TIMES_S: tuple[float, ...] = (6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0,
                                       18.0, 19.0, 20.0, 21.0, 22.0, 23.0, 24.0, 25.0)
"""The settling times [s] the limit is tabulated at."""


class RateModel(str, enum.Enum):
    """How the aileron rate limit enters the LP (see :func:`solve_limit`)."""

    COMMAND = "command"
    SURFACE = "surface"


@dataclass(frozen=True)
class LimitProblem:
    """What the limit is computed for.

    Attributes
    ----------
    num, den : tuple of float
        The plant, aileron [deg] -> roll [deg], highest power first (default: thesis-roll,
        eq. 4.3.9); strictly proper.
    amplitude_deg : float
        The reference step [deg] (the aileron limits scale with it), != 0.
    dt_s : float
        Zero-order-hold period of the command [s].
    horizon_s : float
        Time after the step by which the plant must be at rest at its final value [s].
    preview_s : float
        How long before the step the command may start [s] (0: causal).
    band : float
        Settling band, a fraction of the step.
    aileron_limit_deg, rate_limit_deg_s, time_constant_s : float
        The actuator (Table 2.1.2).
    """

    num: tuple[float, ...] = THESIS_ROLL_NUM
    den: tuple[float, ...] = THESIS_ROLL_DEN
    amplitude_deg: float = 30.0
    dt_s: float = 0.1
    horizon_s: float = 70.0
    preview_s: float = 0.0
    band: float = 0.02
    aileron_limit_deg: float = AILERON_LIMIT_DEG
    rate_limit_deg_s: float = AILERON_RATE_LIMIT_DEG_S
    time_constant_s: float = AILERON_TIME_CONSTANT_S

    def __post_init__(self) -> None:
        object.__setattr__(self, "num", tuple(float(v) for v in self.num))
        object.__setattr__(self, "den", tuple(float(v) for v in self.den))
        if len(self.num) >= len(self.den):
            raise ValueError("the plant must be strictly proper")
        checks = (("amplitude_deg", self.amplitude_deg != 0.0), ("dt_s", self.dt_s > 0.0),
                  ("horizon_s", self.horizon_s > 0.0), ("preview_s", self.preview_s >= 0.0),
                  ("band", 0.0 < self.band < 1.0), ("aileron_limit_deg", self.aileron_limit_deg > 0.0),
                  ("rate_limit_deg_s", self.rate_limit_deg_s > 0.0), ("time_constant_s", self.time_constant_s >= 0.0))
        for name, ok in checks:
            if not (ok and math.isfinite(getattr(self, name))):
                raise ValueError(f"{name}: out of range, got {getattr(self, name)!r}")

    @property
    def dc_gain(self) -> float:
        """Plant gain at s = 0 [deg/deg]: infinite for an integrating plant (a pole at s = 0, as
        the roll angle's own integrator), 0 for a plant with a zero there (no aileron holds a step)."""
        if self.den[-1] == 0.0:
            return math.inf if self.num[-1] != 0.0 else math.nan
        return self.num[-1] / self.den[-1]


@dataclass(frozen=True)
class LimitSolution:
    """The optimal aileron sequence for one settling time.

    Attributes
    ----------
    settling_time_s : float
    undershoot : float
        Least undershoot, a fraction of the step [-] (0 when there is none); NaN if infeasible.
    status : str
        ``"optimal"``, or why not (``"infeasible"``: no sequence settles that fast).
    t_s : ndarray
        Sample times relative to the step [s] (from ``-preview_s``).
    u : ndarray
        Aileron command per sample, per unit step [-] (multiply by the step for degrees).
    y : ndarray
        Roll per sample, per unit step [-].
    smoothness : float
        The weight of the aileron's total variation in the objective (0: the pure limit).
    """

    settling_time_s: float
    undershoot: float
    status: str
    t_s: NDArray[np.float64] = field(repr=False)
    u: NDArray[np.float64] = field(repr=False)
    y: NDArray[np.float64] = field(repr=False)
    smoothness: float = 0.0

    @property
    def undershoot_pct(self) -> float:
        """Undershoot [%] of the step."""
        return 100.0 * self.undershoot


def plant_with_actuator(num: ArrayLike, den: ArrayLike, time_constant_s: float
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Continuous ``(A, B, C)`` of the plant behind a first-order actuator lag.

    States: the plant's in controllable canonical form, then the surface deflection (last).
    Written out with numpy (no python-control) so that the flight process can use it.
    """
    num_a = np.atleast_1d(np.asarray(num, float))
    den_a = np.atleast_1d(np.asarray(den, float))
    num_a, den_a = num_a / den_a[0], den_a / den_a[0]
    n = den_a.size - 1
    a = np.zeros((n, n))
    a[0, :] = -den_a[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, n))
    c[0, n - num_a.size:] = num_a
    if time_constant_s <= 0.0:
        return a, b, c
    aa = np.zeros((n + 1, n + 1))
    aa[:n, :n] = a
    aa[:n, n] = b[:, 0]
    aa[n, n] = -1.0 / time_constant_s
    bb = np.zeros((n + 1, 1))
    bb[n, 0] = 1.0 / time_constant_s
    cc = np.zeros((1, n + 1))
    cc[0, :n] = c[0]
    return aa, bb, cc


def _steady_state(ad: NDArray[np.float64], bd: NDArray[np.float64], c: NDArray[np.float64], y: float
                  ) -> tuple[NDArray[np.float64], float]:
    """The state and aileron ``(x, u)`` at rest with the roll at ``y``: ``x = Ad x + Bd u``, ``C x = y``.

    One square system for every plant: with a DC gain, ``u = y / G(0)``; with an integrator (a pole
    at s = 0, as a roll angle has), ``u = 0`` and the integrator's state carries the roll. A zero at
    s = 0 (or a pole-zero cancellation there) leaves it singular: no aileron holds a step.
    """
    n = ad.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = np.eye(n) - ad
    m[:n, n] = -bd[:, 0]
    m[n, :n] = c[0]
    rhs = np.zeros(n + 1)
    rhs[n] = y
    if np.linalg.cond(m) > 1e12:
        raise ValueError("the plant has a zero at s = 0: no aileron holds a step at rest")
    sol = np.linalg.solve(m, rhs)
    return sol[:n], float(sol[n])


def has_rhp_zero(num: ArrayLike, tol: float = 1e-9) -> bool:
    """Whether the numerator has a zero in the closed right half plane (a non-minimum-phase plant)."""
    z = np.roots(np.trim_zeros(np.asarray(num, float), "f"))
    return bool(np.any(z.real > -tol))


def solve_limit(problem: LimitProblem, settling_time_s: float, *, smoothness: float = 0.0,
                rate_weight: float = 0.0, tracking_weight: float = 0.0,
                rate_model: RateModel | str = "command") -> LimitSolution:
    """Least undershoot for a settling time: the LP of the module docstring.

    Parameters
    ----------
    problem : LimitProblem
    settling_time_s : float
        2 % settling time ``ts`` after the step [s], > 0.
    smoothness : float
        Weight of the aileron's total variation ``sum |u_k - u_(k-1)|`` (per unit step) added
        to the undershoot in the objective; 0 gives the pure limit, a small value (1e-3) a
        smooth command for little undershoot (the pure optimum is bang-bang).
    rate_weight : float
        The same as ``smoothness`` but on the peak change ``max |u_k - u_(k-1)|`` (a rate
        penalty).
    tracking_weight : float
        Weight of ``sum |y_k - 1| dt`` over the samples after ``ts`` [1/s]: 0 for the limit;
        a feed-forward uses it so that the roll goes on to the reference instead of resting on
        the band's edge.
    rate_model : RateModel or str
        ``"command"`` (default): ``|u_k - u_(k-1)| <= rate dt``, the aileron rate limit on the
        command sequence. ``"surface"``: the lag's own rate never exceeds the limit
        (``|u_k - delta_k| <= rate tau``), so the linear model is exact for the rate-limited
        actuator; a little stricter (about 6 % more undershoot), used for feed-forwards
        that must fly as predicted.

    Returns
    -------
    LimitSolution
    """
    from scipy import sparse
    from scipy.optimize import linprog

    p = problem
    rate_model = RateModel(rate_model)
    if not settling_time_s > 0.0:
        raise ValueError(f"settling_time_s must be > 0, got {settling_time_s}")
    a_c, b_c, c_c = plant_with_actuator(p.num, p.den, p.time_constant_s)
    ad, bd = zoh(a_c, b_c, p.dt_s)
    n = ad.shape[0]
    k0 = int(round(p.preview_s / p.dt_s))  # samples of preview before the step
    nk = k0 + int(round(p.horizon_s / p.dt_s))  # commands u_0 .. u_{nk-1}; states x_0 .. x_nk
    t = (np.arange(nk + 1, dtype=np.float64) - k0) * p.dt_s
    amp = abs(p.amplitude_deg)
    u_max = p.aileron_limit_deg / amp
    after = np.nonzero(t >= settling_time_s - 1e-9)[0]
    # Variables: x (n (nk+1)), u (nk), U (1), d (nk: |u_k - u_(k-1)|), m (1: max change),
    # e (|y_k - 1| after ts).
    ix = 0
    iu = n * (nk + 1)
    i_und = iu + nk
    idd = i_und + 1
    im = idd + nk
    ie = im + 1
    nv = ie + after.size
    # equalities: x_0 = 0; x_{k+1} - A x_k - B u_k = 0; x_nk = x_ss; u_{nk-1} = u_ss
    eye = sparse.identity(n, format="csr")
    rows_eq = [sparse.hstack([eye, sparse.csr_matrix((n, nv - n))])]
    big_a = sparse.kron(sparse.eye(nk, nk + 1, k=0), -sparse.csr_matrix(ad)) + sparse.kron(
        sparse.eye(nk, nk + 1, k=1), eye)
    big_b = sparse.kron(sparse.identity(nk), -sparse.csr_matrix(bd))
    rows_eq.append(sparse.hstack([big_a, big_b, sparse.csr_matrix((n * nk, nv - iu - nk))]))
    x_ss, u_ss = _steady_state(ad, bd, c_c, 1.0 if p.amplitude_deg > 0 else -1.0)
    sel = sparse.csr_matrix((np.ones(n), (np.arange(n), ix + n * nk + np.arange(n))), shape=(n, nv))
    last_u = sparse.csr_matrix(([1.0], ([0], [iu + nk - 1])), shape=(1, nv))
    a_eq = sparse.vstack(rows_eq + [sel, last_u]).tocsr()
    b_eq = np.concatenate([np.zeros(n), np.zeros(n * nk), x_ss, [u_ss]])
    sign = 1.0 if p.amplitude_deg > 0 else -1.0
    # y_k (per unit step, signed so that the final value is +1) = sign C x_k
    cy = sparse.kron(sparse.identity(nk + 1), sparse.csr_matrix(sign * c_c)).tocsr()
    pad_y = sparse.csr_matrix((nk + 1, nv - n * (nk + 1)))
    y_of = sparse.hstack([cy, pad_y]).tocsr()
    und_col = sparse.csr_matrix((np.ones(nk + 1), (np.arange(nk + 1), np.full(nk + 1, i_und))), shape=(nk + 1, nv))
    rows_ub = [-y_of - und_col]  # -y_k - U <= 0
    b_ub = [np.zeros(nk + 1)]
    if after.size:
        ya = y_of[after]
        rows_ub += [ya, -ya]
        b_ub += [np.full(after.size, 1.0 + p.band), np.full(after.size, -(1.0 - p.band))]
        ecol = sparse.csr_matrix((np.ones(after.size), (np.arange(after.size), ie + np.arange(after.size))),
                                 shape=(after.size, nv))
        rows_ub += [ya - ecol, -ya - ecol]  # e_k >= |y_k - 1|
        b_ub += [np.ones(after.size), -np.ones(after.size)]
    if rate_model is RateModel.SURFACE and p.time_constant_s > 0.0:
        # |u_k - delta_k| <= rate tau / amp (delta: the surface, the last state): the lag's rate
        # is largest at the start of each held sample, so it never exceeds the limit
        lim = p.rate_limit_deg_s * p.time_constant_s / amp
        k = np.arange(nk)
        du = sparse.csr_matrix((np.concatenate([np.ones(nk), -np.ones(nk)]),
                                (np.concatenate([k, k]), np.concatenate([iu + k, ix + n * k + (n - 1)]))),
                               shape=(nk, nv))
        rows_ub += [du, -du]
        b_ub += [np.full(nk, lim), np.full(nk, lim)]
        rate_rows = None
    else:
        rate_rows = p.rate_limit_deg_s * p.dt_s / amp  # |u_k - u_(k-1)| <= rate dt / amp, below
    # total variation and peak change: d_k >= |u_k - u_(k-1)|, m >= d_k (u_(-1) = 0)
    k = np.arange(nk)
    diff = sparse.csr_matrix((np.concatenate([np.ones(nk), -np.ones(nk - 1)]),
                              (np.concatenate([k, k[1:]]), np.concatenate([iu + k, iu + k[1:] - 1]))), shape=(nk, nv))
    dcol = sparse.csr_matrix((np.ones(nk), (k, idd + k)), shape=(nk, nv))
    mcol = sparse.csr_matrix((np.ones(nk), (k, np.full(nk, im))), shape=(nk, nv))
    rows_ub += [diff - dcol, -diff - dcol, dcol - mcol]
    b_ub += [np.zeros(nk)] * 3
    if rate_rows is not None:
        rows_ub += [diff, -diff]
        b_ub += [np.full(nk, rate_rows)] * 2
    a_ub = sparse.vstack(rows_ub).tocsr()
    cost = np.zeros(nv)
    cost[i_und] = 1.0
    cost[idd:idd + nk] = smoothness
    cost[im] = rate_weight
    cost[ie:] = tracking_weight * p.dt_s
    bounds = ([(None, None)] * (n * (nk + 1)) + [(-u_max, u_max)] * nk + [(0.0, None)]
              + [(0.0, None)] * (nk + 1 + after.size))
    args = dict(A_ub=a_ub, b_ub=np.concatenate(b_ub), A_eq=a_eq, b_eq=b_eq, bounds=bounds)
    res = linprog(cost, method="highs", options={"time_limit": SIMPLEX_TIME_LIMIT_S}, **args)
    # status 4, numerical difficulties (a degenerate optimum near 0 with preview), or 1, the time
    # limit: the interior point method. The simplex of scipy 1.18's HiGHS never ends on some of these
    # LPs (f16-lateral's at a 1.07 s settling time: no iteration counted, so maxiter cannot stop it),
    # where scipy 1.17's finds it infeasible in 2 s and the interior point method in under 1 s.
    if res.status in (1, 4):
        res = linprog(cost, method="highs-ipm", **args)
    if res.status != 0 or res.x is None:
        status = "infeasible" if res.status == 2 else f"not solved: {res.message}"
        nan = np.full(nk + 1, np.nan)
        return LimitSolution(float(settling_time_s), math.nan, status, t, nan[:-1], nan, smoothness)
    xv = res.x
    y = np.asarray(y_of @ xv).ravel()
    u = sign * xv[iu:iu + nk]
    und = max(0.0, float(-y.min()))
    return LimitSolution(float(settling_time_s), und, "optimal", t, u, y, smoothness)


SIMPLEX_TIME_LIMIT_S = 20.0
"""Wall time [s] the simplex gets on one LP before the interior point method takes it over (the
largest LPs here take about 2.5 s)."""


def lp_sampling(den: ArrayLike, settling_time_s: float, *, minimum_phase: bool = False) -> tuple[float, float]:
    """``(dt_s, horizon_s)`` of the LP for a settling time on a plant with denominator ``den``.

    0.1 s and 70 s (the shipped table's) for a slow step; finer for a fast one (0.05 s from 0.5 s,
    0.02 s below), over long enough after the settling time for the slowest pole other than an
    integrator to come to rest (five time constants, within 10-70 s; at most 30 s at 0.02 s, to
    keep the LP small). A horizon too short for a slow mode makes a fast settling time look
    infeasible: the plant must be at rest by the end.

    ``minimum_phase`` (no zero forces an undershoot: the LP only tells whether the step can settle by
    then): at most 30 s at 0.05 s too. The aileron holds the bank against the slow mode and brings it
    to rest well before five of its time constants: on f16-lateral (its spiral mode at 0.067 rad/s,
    74 s for five) the same steps settle and the same do not at 1.10, 1.12 and 1.14 s with 30 s as
    with 70 s, five times as fast (0.7 s a solve against 3-5 s). A horizon too short could only
    make a settling time look infeasible, so the least time it gives is never shorter than the
    70 s one's.
    """
    poles = np.roots(np.trim_zeros(np.asarray(den, float), "f"))
    slow = [abs(p.real) for p in poles if abs(p) > 1e-9 and abs(p.real) > 1e-9]
    tail = 5.0 / min(slow) if slow else 10.0
    ts = float(settling_time_s)
    horizon = float(np.clip(ts + tail, 10.0, 70.0))
    dt = 0.1 if ts >= 5.0 else (0.05 if ts >= 0.5 else 0.02)
    if dt < 0.05 or (minimum_phase and dt < 0.1):
        horizon = min(horizon, 30.0)
    return dt, horizon


def problem_at(base: LimitProblem, settling_time_s: float) -> LimitProblem:
    """``base`` with the sampling of :func:`lp_sampling` for ``settling_time_s`` (its preview
    rounded to whole samples)."""
    dt, horizon = lp_sampling(base.den, settling_time_s, minimum_phase=not has_rhp_zero(base.num))
    return dataclasses.replace(base, dt_s=dt, horizon_s=horizon, preview_s=round(base.preview_s / dt) * dt)


def least_settling_time(limit_pct: Callable[[float], float], undershoot_pct: float = math.inf, *,
                        hint_s: float = 10.0, resolution: float = 0.02) -> float:
    """The least 2 % settling time [s] at which the least undershoot ``limit_pct(ts)`` [%] is at
    most ``undershoot_pct`` (default: any; the actuator-limited minimum time), by bisection (the
    least undershoot falls as the settling time grows) to ``resolution`` of the time (at least
    0.02 s). NaN when none is found within 64 x ``hint_s``.

    On a minimum-phase plant, with ``undershoot_pct`` 0, this is the fastest response the
    actuator allows.
    """
    cap = max(float(undershoot_pct), 0.0) + 1e-6 if math.isfinite(undershoot_pct) else math.inf

    def ok(ts: float) -> bool:
        v = limit_pct(ts)
        return math.isfinite(v) and v <= cap * (1 + 1e-6) + 1e-4

    hi = max(float(hint_s), 0.1)
    for _ in range(7):
        if ok(hi):
            break
        hi *= 2.0
    else:
        return math.nan
    lo = 0.02
    while hi - lo > max(resolution * hi, 0.02):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def limit_curve(problem: LimitProblem, settling_times_s: ArrayLike = SETTLING_TIMES_S) -> NDArray[np.float64]:
    """The limit [-] (fraction of the step) at each settling time; NaN where none settles that fast."""
    return np.array([solve_limit(problem, float(ts)).undershoot for ts in np.atleast_1d(settling_times_s)])


THESIS_ROLL_LIMIT_PCT: dict[float, float] = dict(zip(SETTLING_TIMES_S, (
    53.5687, 33.3118, 23.4799, 17.0766, 12.6252, 9.4488, 7.1432, 5.4333, 4.1552, 3.1836, 2.4485,
    1.8864, 1.4538, 1.1249, 0.872, 0.6759, 0.5241, 0.4072, 0.3164, 0.2457), strict=True))
"""The causal limit of thesis-roll for a 30 deg step [%] at :data:`SETTLING_TIMES_S`:
``100 * limit_curve(LimitProblem())`` rounded to 4 decimals (a test recomputes it)."""


def limit_pct_at(settling_time_s: float, table: dict[float, float] | None = None) -> float:
    """The limit [%] at a settling time, interpolated in log(limit) (close to exponential in ts).

    Parameters
    ----------
    settling_time_s : float
        [s]
    table : dict of float to float, optional
        Settling time [s] -> limit [%]; default :data:`THESIS_ROLL_LIMIT_PCT` (30 deg step).

    Returns
    -------
    float
        [%]; NaN outside the table's settling times (6-25 s by default) or for a non-finite input.
    """
    tab = THESIS_ROLL_LIMIT_PCT if table is None else table
    ts = np.array(sorted(tab), float)
    lim = np.array([tab[k] for k in sorted(tab)], float)
    ok = np.isfinite(lim) & (lim > 0.0)
    ts, lim = ts[ok], lim[ok]
    if ts.size < 2 or not math.isfinite(settling_time_s) or not ts[0] <= settling_time_s <= ts[-1]:
        return math.nan
    return math.exp(float(np.interp(settling_time_s, ts, np.log(lim))))


def times_the_limit(settling_time_s: float, undershoot_pct: float, table: dict[float, float] | None = None) -> float:
    """How many times the limit at its own settling time an undershoot is ("N x the limit").

    NaN when the settling time is outside the table or either figure is not finite.
    """
    at = limit_pct_at(settling_time_s, table)
    if not (math.isfinite(at) and math.isfinite(undershoot_pct)):
        return math.nan
    return float(undershoot_pct) / at


@functools.lru_cache(maxsize=64)
def _limit_pct_lp(settling_time_s: float, amplitude_deg: float, preview_s: float = 0.0) -> float:
    return solve_limit(LimitProblem(amplitude_deg=amplitude_deg, preview_s=preview_s), settling_time_s).undershoot_pct


def against_limit(settling_time_s: float, undershoot_pct: float, *, model: str = "thesis-roll",
                  amplitude_deg: float = 30.0, preview_s: float = 0.0) -> dict[str, float | str]:
    """A flight's settling and undershoot beside the limit at its settling time ("N x the limit").

    The shipped table serves thesis-roll at 30 deg without preview; another amplitude or a
    preview (a flight that knew its reference ``preview_s`` ahead) solves the LP at that
    settling time (about a second); a minimum-phase model has no limit.

    Returns
    -------
    dict
        ``limit_pct`` [%], ``x_the_limit`` [-] (NaN when there is none) and ``text``, a phrase
        for a summary line.
    """
    nan = math.nan
    if model != "thesis-roll":
        return {"limit_pct": nan, "x_the_limit": nan, "text": f"no limit: {model} is minimum phase"}
    if not (math.isfinite(settling_time_s) and math.isfinite(undershoot_pct)):
        return {"limit_pct": nan, "x_the_limit": nan, "text": "x the limit: n/a (no settling time)"}
    if abs(abs(amplitude_deg) - 30.0) < 1e-9 and preview_s == 0.0:
        at = limit_pct_at(settling_time_s)
    else:
        at = _limit_pct_lp(round(float(settling_time_s), 1), float(amplitude_deg), float(preview_s))
    if not (math.isfinite(at) and at > 0.0):
        return {"limit_pct": nan, "x_the_limit": nan,
                "text": f"x the limit: n/a (settling {settling_time_s:.1f} s outside "
                        f"{SETTLING_TIMES_S[0]:g}-{SETTLING_TIMES_S[-1]:g} s)"}
    x = float(undershoot_pct) / at
    what = "the limit" if preview_s == 0.0 else f"the limit with {preview_s:g} s of preview"
    return {"limit_pct": at, "x_the_limit": x, "text": f"{x:.2f} x {what} ({at:.3g} % at {settling_time_s:.1f} s)"}
