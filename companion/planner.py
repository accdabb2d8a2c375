"""The aileron plan for the reference actually flown: one small linear program, built once, re-solved on events.

Given the state of the model (the plant behind its actuator lag, from the companion's estimate),
the reference over a horizon (a step as it happens, held; or the known plan, with its preview),
and the actuator (deflection limit, rate limit, lag), :class:`RollPlanner` computes the aileron
sequence that is optimal for the actuator, sampled at ``dt_s`` (zero-order hold):

    minimise   sum_j f_j (w_u (U_j + O_j) + sum_(k in j) (c_k v_k + eps_e e_k dt))  +  eps_d sum_k |u_k - u_(k-1)|

over ``u_0 .. u_(N-1)`` where ``y_k`` is the predicted roll, and subject to

- the model, ``x_(k+1) = A x_k + B u_k``, ``y_k = y_off + g C x_k`` (``g``: the plant's gain as
  estimated in flight, 1 nominally), ``x_0`` the state estimate;
- ``|u_k| <= limit``, and the surface's own rate within the limit, ``|u_k - delta_k| <= rate tau``
  (``delta_k`` the lag's state: with the command held over a sample its rate is largest at the
  start, so the rate-limited actuator flies exactly as the linear model says;
  :mod:`tools.design.causal_limit`'s ``rate_model="surface"``);
- ``|y_k| <= bank limit``;
- per leg ``j`` of the reference (:meth:`RollPlanner.legs`: the one being flown, then each change
  ahead; a ramp is one leg), its wrong-way run ``U_j`` and its overshoot ``O_j``, as the figures
  judge each leg: the roll goes no further the wrong way than ``U_j`` from where it was when the
  leg's window began (a later leg: where the roll was when the previous one should have settled,
  or got to its value; the leg being flown: where the roll is, or its reference if the roll is
  past it), and from its change to the next no further past its new reference than ``O_j`` (for a
  step from rest ``U_0`` is the undershoot of the limit LP). Each leg's terms are weighed by
  ``f_j = 30 deg / |leg|`` (a hold: 1), so that every leg is bounded against its own size and a
  small leg is not spent for a large one's speed; the maxima are chains of per-sample bounds
  (``M_k >= M_(k+1)`` inside a leg), so the matrix stays fixed and a solve changes bounds and costs;
- the settling band's violation ``v_k >= |y_k - r_k| - band`` (``band``: 2 % of the change to
  fly), weighed by ``c_k``, which grows with time: late violations cost most, so the roll enters
  the band as early as the undershoot allows, and a minimum-phase roll loop (no undershoot to
  pay) gets the fastest response the actuator allows; ``e_k = |y_k - r_k|`` (a small weight)
  makes the roll go on to the reference inside the band; the aileron's total variation (a
  smaller one) smooths the bang-bang optimum;
- at the end of the horizon the model rests at the equilibrium of the last reference (so the
  plan's tail holds; integrating models included: their equilibrium aileron is 0).

The trade between undershoot and settling is ``w_u`` against ``c_k``; the default weights put a
30 deg step on the thesis plant near its causal limit at about 12 s (docs/design.md section 9).

The matrix is fixed for a model and a horizon: a solve changes bounds and costs only (the state,
the reference, the legs, the gain enter through them), so HiGHS (``highspy``: the solver without scipy's
wrapper, which would add scipy.optimize's ~21 MB to the flight process) re-starts from the last
basis. The LP is written by hand because python-control has no constrained optimiser and the
flight process must not import one. No I/O, no clock, no threads: the caller decides when to
solve (:mod:`companion.plan_control`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.sampling import zoh_siso

__all__ = ["PlannerSettings", "Plan", "RollPlanner", "model_zoh", "equilibrium"]

AILERON_LIMIT_DEG = 21.5
AILERON_RATE_LIMIT_DEG_S = 80.0
AILERON_TIME_CONSTANT_S = 0.0495
"""Table 2.1.2 (the same constants as companion.design.models)."""
PLAN_TIME_LIMIT_S = 5.0  # the most one solve may take [s] (the largest measured take under 1 s on a loaded machine)


@dataclass(frozen=True)
class PlannerSettings:
    """What the planner optimises (see the module docstring for the symbols).

    Attributes
    ----------
    dt_s : float
        Plan sample period [s]; the loop holds each sample (its ticks fall inside it).
    horizon_s : float
        Plan length [s]; the model rests at the last reference's equilibrium at its end.
    band : float
        Settling band the plan keeps, a fraction of the change to fly (1.2 %: inside the 2 % that
        settling is judged by, so the feedback and the sampling have room).
    band_floor_rad : float
        The band is never narrower than this [rad] (small changes; one PWM step is ~0.05 deg).
    undershoot_weight : float
        ``w_u``, per radian of ``U`` or ``O``.
    band_penalty : float
        Per radian-second outside the band where the plan must be in it (large: the band is a
        constraint a plan breaks only where no aileron can keep it).
    pre_action_s : float
        With a known next change (preview), the leg before it may leave its band this long before
        that change [s], for the next leg's pre-action (its optimum starts seconds early).
    tracking_weight : float
        ``eps_e`` [1/s] on ``|y - r|``.
    smoothness : float
        ``eps_d`` on the aileron's changes (per radian).
    aileron_limit_rad, rate_limit_rad_s, time_constant_s : float
        The actuator (Table 2.1.2).
    bank_limit_rad : float
        The plan never rolls past this [rad].
    leg_norm_rad, leg_norm_floor_rad : float
        Each leg's weights are ``leg_norm_rad / max(|leg|, leg_norm_floor_rad)`` (30 deg: a 30 deg
        step weighs as before legs were weighed at all).
    min_leg_rad : float
        A change of the reference smaller than this is no leg of its own (the one before goes on).
    ceiling_rad : float
        No leg is planned to a roll past this [rad], nor settles past it: the reference is clipped
        to it, and the band's outer side is cut off there (softly, as the band: ``band_penalty``),
        where a leg to a reference at it would otherwise spend up to its band past it. The
        companion sets it a little inside its bank limit (:data:`companion.plan_control.CEILING_MARGIN_RAD`).
    """

    dt_s: float = 0.1
    horizon_s: float = 30.0
    band: float = 0.012
    band_floor_rad: float = math.radians(0.1)
    undershoot_weight: float = 1.0
    band_penalty: float = 100.0
    pre_action_s: float = 6.0
    tracking_weight: float = 0.1
    smoothness: float = 2e-3
    aileron_limit_rad: float = math.radians(AILERON_LIMIT_DEG)
    rate_limit_rad_s: float = math.radians(AILERON_RATE_LIMIT_DEG_S)
    time_constant_s: float = AILERON_TIME_CONSTANT_S
    bank_limit_rad: float = math.radians(75.0)
    leg_norm_rad: float = math.radians(30.0)
    leg_norm_floor_rad: float = math.radians(1.0)
    min_leg_rad: float = math.radians(0.2)
    ceiling_rad: float = math.inf

    def __post_init__(self) -> None:
        if not self.ceiling_rad > 0.0:
            raise ValueError(f"ceiling_rad must be positive, got {self.ceiling_rad!r}")
        for name in ("dt_s", "horizon_s", "band", "undershoot_weight", "band_penalty",
                     "aileron_limit_rad", "rate_limit_rad_s", "bank_limit_rad", "leg_norm_rad", "leg_norm_floor_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        for name in ("min_leg_rad", "band_floor_rad", "pre_action_s", "tracking_weight", "smoothness", "time_constant_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0 and finite, got {v!r}")
        if self.horizon_s < 10 * self.dt_s:
            raise ValueError(f"horizon_s must be at least 10 samples, got {self.horizon_s!r}")

    @property
    def n_samples(self) -> int:
        """Commands in the plan."""
        return int(round(self.horizon_s / self.dt_s))


@dataclass(frozen=True)
class Plan:
    """One solve's result.

    Attributes
    ----------
    u : ndarray
        Aileron per plan sample [rad] (``N``; after the plan, the last value holds).
    y : ndarray
        Predicted roll at each sample [rad] (``N + 1``, from the start state).
    x : ndarray
        Model state at each sample (``N + 1`` rows).
    status : str
        ``"optimal"`` or why not (then ``u`` and ``y`` are empty).
    solve_s : float
        Wall time of the solve [s] (HiGHS and the bounds' update).
    iterations : int
        Simplex iterations (small when warm-started).
    undershoot_rad, overshoot_rad : float
        ``U`` and ``O`` of the solution [rad].
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    x: NDArray[np.float64]
    status: str
    solve_s: float
    iterations: int = 0
    undershoot_rad: float = math.nan
    overshoot_rad: float = math.nan
    gain: float = 1.0
    meta: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "optimal"


def model_zoh(num: ArrayLike, den: ArrayLike, dt_s: float, lag_s: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(Ad, Bd, C)`` of ``num/den`` (strictly proper) behind a first-order lag ``lag_s`` (may be 0),
    zero-order hold at ``dt_s``. States: the plant's in controllable canonical form, then the
    surface deflection (last) when there is a lag (:func:`protocol.sampling.zoh_siso`, so that the
    flight process needs no python-control)."""
    num_a = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den_a = np.trim_zeros(np.atleast_1d(np.asarray(den, float)), "f")
    if num_a.size == 0 or den_a.size <= num_a.size:
        raise ValueError("the model must be strictly proper with a non-zero numerator")
    return zoh_siso(num_a, den_a, dt_s, lag_s)


def equilibrium(ad: NDArray[np.float64], bd: NDArray[np.float64], c: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], float]:
    """The state and aileron that hold a unit output: ``x = A x + B u``, ``C x = 1``.

    One square solve, valid for integrating models too (their aileron is 0) as long as the model
    has no zero at s = 0 (then no aileron holds a bank).
    """
    m = ad.shape[0]
    k = np.zeros((m + 1, m + 1))
    k[:m, :m] = np.eye(m) - ad
    k[:m, m] = -bd
    k[m, :m] = c
    rhs = np.zeros(m + 1)
    rhs[m] = 1.0
    try:
        sol = np.linalg.solve(k, rhs)
    except np.linalg.LinAlgError:
        raise ValueError("the model cannot hold a bank (a zero at s = 0)") from None
    return sol[:m], float(sol[m])


class RollPlanner:
    """The LP of the module docstring for one model, built once; :meth:`solve` per plan.

    Parameters
    ----------
    num, den : array_like
        The model, aileron -> roll (either both in degrees or both in radians: the ratio is the
        same), highest power first; strictly proper.
    settings : PlannerSettings
    sampled : (Ad, Bd, C), optional
        :func:`model_zoh` of the model at the settings' period and lag, where the caller has it
        (the flight process sends its own to the solver process: both plan on the same matrices).
    """

    def __init__(self, num: ArrayLike, den: ArrayLike, settings: PlannerSettings | None = None, *,
                 sampled: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None) -> None:
        import highspy  # the LP solver; imported here so that the module's import stays light

        self.settings = s = settings or PlannerSettings()
        if sampled is None:
            self.ad, self.bd, self.c = model_zoh(num, den, s.dt_s, s.time_constant_s)
        else:
            self.ad, self.bd, self.c = (np.array(v, dtype=float) for v in sampled)
        self.x_unit, self.u_unit = equilibrium(self.ad, self.bd, self.c)
        self.has_lag = s.time_constant_s > 0.0
        m = self.ad.shape[0]
        nk = s.n_samples
        self.m, self.nk = m, nk
        # variables: x_0..x_N (m each), y_0..y_N, u_0..u_(N-1), v_1..v_N, e_1..v_N, d_0..d_(N-1), then
        # per sample 0..N the legs' chains: the wrong-way bound M and its reference point Q of two
        # chains (consecutive legs' windows overlap; a leg takes chain j % 2), the overshoot bound P
        self.ix = 0
        self.iy = m * (nk + 1)
        self.iu = self.iy + nk + 1
        self.iv = self.iu + nk
        self.ie = self.iv + nk
        self.id = self.ie + nk
        self.im = (self.id + nk, self.id + nk + (nk + 1))
        self.iq = (self.im[1] + (nk + 1), self.im[1] + 2 * (nk + 1))
        self.io = self.iq[1] + (nk + 1)
        nv = self.io + nk + 1
        self.nv = nv
        rows: list[tuple[list[int], list[float]]] = []  # each row: (columns, values)
        lo: list[float] = []
        hi: list[float] = []
        inf = highspy.kHighsInf

        def row(cols: list[int], vals: list[float], lower: float, upper: float) -> int:
            rows.append((cols, vals))
            lo.append(lower)
            hi.append(upper)
            return len(rows) - 1

        def xcol(k: int, i: int) -> int:
            return self.ix + m * k + i

        # dynamics: x_(k+1) - A x_k - B u_k = 0
        for k in range(nk):
            for i in range(m):
                cols = [xcol(k + 1, i)] + [xcol(k, j) for j in range(m) if self.ad[i, j] != 0.0]
                vals = [1.0] + [-self.ad[i, j] for j in range(m) if self.ad[i, j] != 0.0]
                if self.bd[i] != 0.0:
                    cols.append(self.iu + k)
                    vals.append(-self.bd[i])
                row(cols, vals, 0.0, 0.0)
        # y_k - C x_k = 0 (the model's output; the gain and offset enter through the bounds)
        for k in range(nk + 1):
            cols = [self.iy + k] + [xcol(k, j) for j in range(m) if self.c[j] != 0.0]
            vals = [1.0] + [-self.c[j] for j in range(m) if self.c[j] != 0.0]
            row(cols, vals, 0.0, 0.0)
        # the surface's rate: |u_k - delta_k| <= rate tau
        if self.has_lag:
            lim = s.rate_limit_rad_s * s.time_constant_s
            for k in range(nk):
                row([self.iu + k, xcol(k, m - 1)], [1.0, -1.0], -lim, lim)
        else:  # no lag: the command's own rate, |u_k - u_(k-1)| <= rate dt (the first against u_prev)
            lim = s.rate_limit_rad_s * s.dt_s
            for k in range(1, nk):
                row([self.iu + k, self.iu + k - 1], [1.0, -1.0], -lim, lim)
        # each leg's wrong way (all bounds set per solve, free where no leg asks for them), per chain:
        # y_k - Q_k + M_k >= 0 (a leg up), y_k - Q_k - M_k <= 0 (down), k = 1..N; M_k - M_(k+1) >= 0
        # and Q_(k+1) - Q_k = 0 inside a leg's window (so M at its first sample is the leg's largest
        # wrong-way run, from Q: the roll where the window starts, Q_p - y_p = 0)
        self.r_wu_up, self.r_wu_dn, self.r_mchain, self.r_qchain, self.r_qlink = [], [], [], [], []
        for c in range(2):
            self.r_wu_up.append(len(rows))
            for k in range(1, nk + 1):
                row([self.iy + k, self.iq[c] + k, self.im[c] + k], [1.0, -1.0, 1.0], -inf, inf)
            self.r_wu_dn.append(len(rows))
            for k in range(1, nk + 1):
                row([self.iy + k, self.iq[c] + k, self.im[c] + k], [1.0, -1.0, -1.0], -inf, inf)
            self.r_mchain.append(len(rows))
            for k in range(nk):
                row([self.im[c] + k, self.im[c] + k + 1], [1.0, -1.0], -inf, inf)
            self.r_qchain.append(len(rows))
            for k in range(nk):
                row([self.iq[c] + k + 1, self.iq[c] + k], [1.0, -1.0], -inf, inf)
            self.r_qlink.append(len(rows))
            for k in range(1, nk + 1):
                row([self.iq[c] + k, self.iy + k], [1.0, -1.0], -inf, inf)
        # each leg's overshoot past its new reference: y_k - P_k <= b (up), y_k + P_k >= b (down),
        # P_k - P_(k+1) >= 0 from the leg's change to the next
        self.r_ov_up = len(rows)
        for k in range(1, nk + 1):
            row([self.iy + k, self.io + k], [1.0, -1.0], -inf, inf)
        self.r_ov_dn = len(rows)
        for k in range(1, nk + 1):
            row([self.iy + k, self.io + k], [1.0, 1.0], -inf, inf)
        self.r_ochain = len(rows)
        for k in range(nk):
            row([self.io + k, self.io + k + 1], [1.0, -1.0], -inf, inf)
        # band: y_k - v_k <= r_k + b ; y_k + v_k >= r_k - b
        self.r_band_hi = len(rows)
        for k in range(1, nk + 1):
            row([self.iy + k, self.iv + k - 1], [1.0, -1.0], -inf, inf)
        self.r_band_lo = len(rows)
        for k in range(1, nk + 1):
            row([self.iy + k, self.iv + k - 1], [1.0, 1.0], -inf, inf)
        # tracking: y_k - e_k <= r_k ; y_k + e_k >= r_k
        self.r_trk_hi = len(rows)
        for k in range(1, nk + 1):
            row([self.iy + k, self.ie + k - 1], [1.0, -1.0], -inf, inf)
        self.r_trk_lo = len(rows)
        for k in range(1, nk + 1):
            row([self.iy + k, self.ie + k - 1], [1.0, 1.0], -inf, inf)
        # total variation: d_k >= |u_k - u_(k-1)|, u_(-1) = u_prev (bounds of the first two rows)
        self.r_tv = len(rows)
        for k in range(nk):
            if k == 0:
                row([self.iu, self.id], [1.0, -1.0], -inf, 0.0)
                row([self.iu, self.id], [1.0, 1.0], 0.0, inf)
            else:
                row([self.iu + k, self.iu + k - 1, self.id + k], [1.0, -1.0, -1.0], -inf, 0.0)
                row([self.iu + k, self.iu + k - 1, self.id + k], [1.0, -1.0, 1.0], 0.0, inf)
        nr = len(rows)
        self.nr = nr
        # column-wise sparse matrix
        col_entries: list[list[tuple[int, float]]] = [[] for _ in range(nv)]
        for r_i, (cols, vals) in enumerate(rows):
            for cj, vj in zip(cols, vals, strict=True):
                col_entries[cj].append((r_i, vj))
        start = [0]
        index: list[int] = []
        value: list[float] = []
        for entries in col_entries:
            for r_i, vj in entries:
                index.append(r_i)
                value.append(vj)
            start.append(len(index))
        t_s = np.arange(1, nk + 1) * s.dt_s
        self.t_s = np.concatenate([[0.0], t_s])
        cost = np.zeros(nv)
        cost[self.iv:self.iv + nk] = s.band_penalty * s.dt_s
        cost[self.ie:self.ie + nk] = s.tracking_weight * s.dt_s
        cost[self.id:self.id + nk] = s.smoothness
        col_lo = np.full(nv, -inf)
        col_hi = np.full(nv, inf)
        col_lo[self.iu:self.iu + nk] = -s.aileron_limit_rad
        col_hi[self.iu:self.iu + nk] = s.aileron_limit_rad
        col_lo[self.iv:] = 0.0  # v, e, d, M, P >= 0
        col_lo[self.iq[0]:self.iq[1] + nk + 1] = -inf  # Q: a roll
        lp = highspy.HighsLp()
        lp.num_col_ = nv
        lp.num_row_ = nr
        lp.col_cost_ = cost
        lp.col_lower_ = col_lo
        lp.col_upper_ = col_hi
        lp.row_lower_ = np.asarray(lo, float)
        lp.row_upper_ = np.asarray(hi, float)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.asarray(start, np.int32)
        lp.a_matrix_.index_ = np.asarray(index, np.int32)
        lp.a_matrix_.value_ = np.asarray(value, float)
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        # re-solves change bounds only: the dual simplex restarts from the last basis, and presolve
        # (which would discard it) is off
        h.setOptionValue("presolve", "off")
        h.setOptionValue("solver", "simplex")
        # a solve that has not ended in this time is not waited for (a realtime answer this late is
        # stale anyway): "not solved: Time limit reached", the plan kept. HiGHS compares its limit
        # with its run clock, which adds up over every run of this object: each solve sets it anew
        # from where that clock stands (a fixed limit failed every solve once 5 s had been spent)
        h.setOptionValue("time_limit", PLAN_TIME_LIMIT_S)
        h.passModel(lp)
        self._h = h
        self._inf = inf
        self._kk = np.arange(1, nk + 1, dtype=np.int32)
        self._cost = cost
        self._cost_cols = np.arange(self.iv, nv, dtype=np.int32)  # the costs set per solve (legs' weights)
        self._optimal = highspy.HighsModelStatus.kOptimal
        self._notset = highspy.HighsModelStatus.kNotset
        self.retried = 0  # solves run again with presolve after HiGHS stopped without a status
        self.solves = 0
        self.time_limit_s = PLAN_TIME_LIMIT_S

    def _set_rows(self, first: int, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> None:
        idx = np.arange(first, first + lower.size, dtype=np.int32)
        self._h.changeRowsBounds(idx.size, idx, lower, upper)  # type: ignore[attr-defined]  # not in the stubs

    def band_mask(self, reference: NDArray[np.float64], r_before: float, since_change_s: float,
                  settle_s: float) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Which samples ``1 .. N`` must be in the band, and each sample's leg size [rad].

        A leg starts at each change of the reference (the first at ``-since_change_s``, from
        ``r_before``); its samples ``settle_s`` or more after its start must be in the band. A ramp
        (the reference changes every sample) never starts a leg long enough to be held to one.
        """
        s = self.settings
        r = reference
        nk = r.size
        t = np.arange(1, nk + 1) * s.dt_s
        prev = np.concatenate([[r[0]], r[:-1]])
        tol = max(1e-9, 1e-6 * float(np.max(np.abs(r))))
        moved = np.abs(r - prev) > tol
        moved[0] = False
        start_t = np.where(moved, t, -np.inf)
        start_t[0] = -since_change_s if not moved[0] else t[0]
        last_start = np.maximum.accumulate(start_t)
        before = np.where(moved, prev, np.nan)
        before[0] = r_before
        # the reference before each leg, carried forward
        idx = np.where(~np.isnan(before), np.arange(nk), 0)
        np.maximum.accumulate(idx, out=idx)
        leg = np.abs(r - before[idx])
        # the next leg's start after each sample: a leg need not hold its band in the last
        # pre_action_s before the next one starts, so that the next leg can act ahead of its change
        next_t = np.where(moved, t, np.inf)
        next_t = np.minimum.accumulate(next_t[::-1])[::-1]
        next_after = np.concatenate([next_t[1:], [np.inf]])
        enforce = (t - last_start >= settle_s - 1e-9) & (next_after - t > s.pre_action_s)
        return enforce, leg

    def legs(self, reference: NDArray[np.float64], r_before: float, since_change_s: float = 0.0,
             settle_s: float = 12.0) -> list[dict[str, float]]:
        """The legs of a reference window (samples ``1 .. N``), as the figures judge them: leg 0 is
        the one being flown (from ``r_before``), each later one starts where the reference starts
        to move (a step, or a ramp: one leg from its start to where it holds again) by more than
        ``min_leg_rad``. Each: ``c`` its first sample (0 for leg 0), ``e`` the first at its new
        value, ``end`` its last sample (before the next leg's start), ``p`` where its wrong way is
        counted from (``pre_action_s`` before its start, not before the previous leg got to its
        value, nor before it should have settled: ``settle_s`` after its start), ``a`` and ``b``
        the reference before and after [rad]."""
        s = self.settings
        r = reference
        nk = r.size
        tol = max(1e-9, 1e-6 * float(np.max(np.abs(r))))
        moved = np.zeros(nk + 1, bool)  # by sample
        moved[2:] = np.abs(np.diff(r)) > tol
        settle = int(round(settle_s / s.dt_s))
        held = abs(float(r[0]) - float(r_before)) < s.min_leg_rad  # leg 0 a hold: settled since ever
        start = -10 * nk if held else -int(round(since_change_s / s.dt_s))
        legs: list[dict[str, float]] = [{"c": 0, "e": 0, "p": 0, "a": float(r_before), "b": float(r[0])}]
        k = 2
        while k <= nk:
            if not moved[k]:
                k += 1
                continue
            c = k
            while k <= nk and moved[k]:
                k += 1
            e = k - 1
            a, b = float(r[c - 2]), float(r[e - 1])
            if abs(b - a) < s.min_leg_rad:
                continue  # too small to be judged as a leg: the one before goes on
            prev = legs[-1]
            legs.append({"c": c, "e": e, "p": min(c, max(start + settle, int(prev["e"]), 1)), "a": a, "b": b})
            start = c
        for i, leg in enumerate(legs):
            leg["end"] = (legs[i + 1]["c"] - 1) if i + 1 < len(legs) else nk
        legs[0]["b"] = float(r[int(legs[0]["end"]) - 1]) if legs[0]["end"] >= 1 else float(r[0])
        return legs

    def solve(self, x0: ArrayLike, reference: ArrayLike, *, u_prev: float = 0.0, y_off: float = 0.0,
              gain: float = 1.0, y_now: float | None = None, r_before: float | None = None,
              since_change_s: float = 0.0, settle_s: float = 12.0) -> Plan:
        """The optimal plan from state ``x0``.

        Parameters
        ----------
        x0 : array_like
            Model state at the plan's start (``m`` values; the surface last).
        reference : array_like
            The reference at samples ``1 .. N`` [rad] (a shorter window is padded by holding its
            last value).
        u_prev : float
            The aileron commanded just before the plan [rad] (the first change is counted from it).
        y_off : float
            Roll of the model's zero state [rad] (the roll at engagement).
        gain : float
            Plant gain relative to the model (1: nominal), > 0.
        y_now : float, optional
            The roll the plan leaves from [rad] (the wrong way of the leg being flown is counted
            from it); default the model's ``y_off + g C x0``.
        r_before : float, optional
            The reference before the leg being flown [rad] (its size sets the band); default ``y_now``.
        since_change_s : float
            How long ago that leg started [s] (0: now).
        settle_s : float
            Each leg must be in its band from this long after its start [s] (softly: a plan that
            cannot settle that fast pays ``band_penalty`` per radian-second outside).

        Returns
        -------
        Plan
        """
        t0 = time.perf_counter()
        s = self.settings
        nk, m = self.nk, self.m
        x0a = np.asarray(x0, float).reshape(m)
        r = np.asarray(reference, float).reshape(-1)
        if r.size < nk:
            r = np.concatenate([r, np.full(nk - r.size, r[-1] if r.size else 0.0)])
        r = r[:nk]
        if math.isfinite(s.ceiling_rad):  # a reference past the ceiling is flown to it
            r = np.clip(r, -s.ceiling_rad, s.ceiling_rad)
        g = float(gain)
        if not (math.isfinite(g) and g > 0.0):
            raise ValueError(f"gain must be positive and finite, got {gain!r}")
        y0 = y_off + g * float(self.c @ x0a) if y_now is None else float(y_now)
        rb = y0 if r_before is None else float(r_before)
        enforce, leg = self.band_mask(r, rb, since_change_s, settle_s)
        # in the model's units: y_model = (roll - y_off) / g
        rm = (r - y_off) / g
        y0m = (y0 - y_off) / g
        band = np.maximum(s.band * leg, s.band_floor_rad) / g
        inf = self._inf
        infs = np.full(nk, inf)
        legs = self._set_legs(r, rb, y0, y_off, g, since_change_s, settle_s)
        hi_band, lo_band = rm + band, rm - band
        if math.isfinite(s.ceiling_rad):  # the band's side past the ceiling cut off (r is inside it, clipped above)
            hi_band = np.minimum(hi_band, (s.ceiling_rad - y_off) / g)
            lo_band = np.maximum(lo_band, (-s.ceiling_rad - y_off) / g)
        self._set_rows(self.r_band_hi, -infs, np.where(enforce, hi_band, inf))
        self._set_rows(self.r_band_lo, np.where(enforce, lo_band, -inf), infs)
        # tracking (to the centre of the band) only where the band holds: before, it would buy
        # speed with undershoot
        self._set_rows(self.r_trk_hi, -infs, np.where(enforce, rm, inf))
        self._set_rows(self.r_trk_lo, np.where(enforce, rm, -inf), infs)
        self._set_rows(self.r_tv, np.array([-inf, u_prev]), np.array([u_prev, inf]))
        # columns: x_0 fixed, x_N at the last reference's equilibrium, u_(N-1) its aileron, |y| <= bank
        r_end = float(rm[-1])
        x_end = self.x_unit * r_end
        u_end = self.u_unit * r_end
        lim = s.aileron_limit_rad
        if abs(u_end) > lim:
            u_end = math.copysign(lim, u_end)  # the bank cannot be held: hold what the surface can
            x_end = self.x_unit * (u_end / self.u_unit)
        x0_cols = np.arange(self.ix, self.ix + m, dtype=np.int32)
        xn_cols = np.arange(self.ix + m * nk, self.ix + m * (nk + 1), dtype=np.int32)
        self._h.changeColsBounds(m, x0_cols, x0a, x0a)
        self._h.changeColsBounds(m, xn_cols, x_end, x_end)
        ylo = (-s.bank_limit_rad - y_off) / g
        yhi = (s.bank_limit_rad - y_off) / g
        y_cols = np.arange(self.iy + 1, self.iy + nk + 1, dtype=np.int32)
        self._h.changeColsBounds(nk, y_cols, np.full(nk, min(ylo, y0m)), np.full(nk, max(yhi, y0m)))
        ulast = np.array([self.iu + nk - 1], dtype=np.int32)
        self._h.changeColsBounds(1, ulast, np.array([u_end]), np.array([u_end]))
        status = self._run()
        self.solves += 1
        if status == self._notset:
            # HiGHS's dual simplex can stop at its first iteration without a status on this LP from
            # no useful basis (a cold solve: the first one, or after a failed one), where a solve
            # with presolve finds the optimum (and the other way round at other settling times):
            # the same solve once more with presolve switched, so that a cold solve's failure is
            # not taken for a settling time no plan can meet
            self._h.setOptionValue("presolve", "on")
            status = self._run()
            self._h.setOptionValue("presolve", "off")
            self.retried += 1
        info = self._h.getInfo()
        dt = time.perf_counter() - t0
        if status != self._optimal:
            empty = np.zeros(0)
            return Plan(empty, empty, np.zeros((0, m)), f"not solved: {self._h.modelStatusToString(status)}", dt,
                        int(info.simplex_iteration_count), gain=g)
        xv = np.asarray(self._h.getSolution().col_value)
        xs = xv[self.ix:self.ix + m * (nk + 1)].reshape(nk + 1, m)
        y = y_off + g * xv[self.iy:self.iy + nk + 1]
        u = xv[self.iu:self.iu + nk].copy()
        outside = float(np.sum(xv[self.iv:self.iv + nk])) * g * s.dt_s
        under = [g * float(xv[self.im[i % 2] + int(lg["p"])]) for i, lg in enumerate(legs)]
        over = [g * float(xv[self.io + int(lg["c"])]) for lg in legs]
        return Plan(u, y, xs, "optimal", dt, int(info.simplex_iteration_count), max(under), max(over), g,
                    {"outside_band_rad_s": outside, "settle_s": settle_s, "legs": float(len(legs)),
                     "undershoot_leg0_rad": under[0], "overshoot_leg0_rad": over[0]})

    def _run(self) -> Any:  # highspy.HighsModelStatus (highspy is imported in __init__ only)
        """One HiGHS run within :attr:`time_limit_s` of its own (HiGHS's run clock adds up over the
        planner's life, so the limit is set from it each time); the model status."""
        self._h.setOptionValue("time_limit", self._h.getRunTime() + self.time_limit_s)
        self._h.run()
        return self._h.getModelStatus()

    def _set_legs(self, r: NDArray[np.float64], r_before: float, y_now: float, y_off: float, g: float,
                  since_change_s: float, settle_s: float) -> list[dict[str, float]]:
        """The bounds and weights of each leg's wrong way and overshoot, and the legs' weights on the
        band and the tracking (all in the model's units: ``(roll - y_off) / g``)."""
        s = self.settings
        nk = self.nk
        inf = self._inf
        legs = self.legs(r, r_before, since_change_s, settle_s)
        wu_lo = [np.full(nk + 1, -inf), np.full(nk + 1, -inf)]  # by sample 0..N (0 unused)
        wd_hi = [np.full(nk + 1, inf), np.full(nk + 1, inf)]
        mch = [np.full(nk, -inf), np.full(nk, -inf)]
        qch = [(np.full(nk, -inf), np.full(nk, inf)) for _ in range(2)]
        qln = [(np.full(nk + 1, -inf), np.full(nk + 1, inf)) for _ in range(2)]
        ov_hi = np.full(nk + 1, inf)
        ov_lo = np.full(nk + 1, -inf)
        och = np.full(nk, -inf)
        q0 = [(-inf, inf), (-inf, inf)]
        cost = self._cost.copy()
        per_sample = np.ones(nk + 1)  # each sample's weight: its leg's (on the band and the tracking)
        y0m = (y_now - y_off) / g
        for i, lg in enumerate(legs):
            c_, p, end = int(lg["c"]), int(lg["p"]), int(lg["end"])
            a, b = (lg["a"] - y_off) / g, (lg["b"] - y_off) / g
            size = abs(lg["b"] - lg["a"])
            up, hold = b > a, size < s.min_leg_rad
            # a leg's weights in proportion to its size (each judged against its own); a hold (the
            # reference where the roll was engaged) as a leg of leg_norm_rad, and only until the next
            # leg's window: there the roll's moves are that leg's (its pre-action)
            f = 1.0 if hold else s.leg_norm_rad / max(size, s.leg_norm_floor_rad)
            w = s.undershoot_weight * f
            if hold and i + 1 < len(legs):
                end = max(int(legs[i + 1]["p"]) - 1, 0)
            per_sample[max(c_, 1):end + 1] = f
            ch = i % 2
            # the wrong way, from the window's start: for the leg being flown, from where the roll
            # is (or the reference, where the roll is already past it: going back to it is no wrong way)
            if not hold:
                if i == 0:
                    q = min(y0m, b) if up else max(y0m, b)
                    q0[ch] = (q, q)
                else:
                    qln[ch][0][p] = qln[ch][1][p] = 0.0
                lo_k = max(p, 1)
                if up:
                    wu_lo[ch][lo_k:end + 1] = 0.0
                else:
                    wd_hi[ch][lo_k:end + 1] = 0.0
                mch[ch][p:end] = 0.0
                qch[ch][0][p:end] = 0.0
                qch[ch][1][p:end] = 0.0
                cost[self.im[ch] + p] += w
            # the overshoot past the new reference, from the change on (the leg being flown: past
            # where the roll is, if it is further)
            hi = max(b, y0m) if i == 0 else b
            lo = min(b, y0m) if i == 0 else b
            if up or hold:
                ov_hi[max(c_, 1):end + 1] = hi
            if not up or hold:
                ov_lo[max(c_, 1):end + 1] = lo
            och[c_:end] = 0.0
            cost[self.io + c_] += w
        infs = np.full(nk, inf)
        for ch in range(2):
            self._set_rows(self.r_wu_up[ch], wu_lo[ch][1:], infs)
            self._set_rows(self.r_wu_dn[ch], -infs, wd_hi[ch][1:])
            self._set_rows(self.r_mchain[ch], mch[ch], infs)
            self._set_rows(self.r_qchain[ch], qch[ch][0], qch[ch][1])
            self._set_rows(self.r_qlink[ch], qln[ch][0][1:], qln[ch][1][1:])
            col = np.array([self.iq[ch]], dtype=np.int32)
            self._h.changeColsBounds(1, col, np.array([q0[ch][0]]), np.array([q0[ch][1]]))
        self._set_rows(self.r_ov_up, -infs, ov_hi[1:])
        self._set_rows(self.r_ov_dn, ov_lo[1:], infs)
        self._set_rows(self.r_ochain, och, infs)
        cost[self.iv:self.iv + nk] *= per_sample[1:]
        cost[self.ie:self.ie + nk] *= per_sample[1:]
        cc = self._cost_cols
        self._h.changeColsCost(cc.size, cc, cost[cc])
        return legs
