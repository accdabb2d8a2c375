"""The Pareto front of true-roll settling time against undershoot, searched over 1-DOF and 2-DOF controllers.

Four structures share one parameter vector ``(kp, ki, beta, tz, tp, zeta)`` (see
:mod:`tools.design.twodof`): ``pi`` (beta = 0, no pre-filter), ``pi-ffc`` (beta > 0, no
pre-filter), ``pi+prefilter`` and ``pi-ffc+prefilter``. Every candidate must keep the feedback loop
``K G`` sound: the controller stable apart from its integrator, the closed loop stable, phase
margin >= 45 deg and gain margin >= 6 dB (the pre-filter does not enter the loop, so it cannot
spoil them). The two objectives are the 2 % settling time and the undershoot of the TRUE roll's
unit-step response ``F K G / (1 + K G)``.

The search (:func:`search_frontier`) is stochastic and fully vectorised: random feedback designs
are screened by their margins on a frequency grid (:func:`tools.design.batch.margins`),
random pre-filters are paired with the feasible ones, and a few rounds of local perturbation
of each structure's non-dominated points refine the front (a (mu + lambda) evolution strategy).
Step responses are exact at the samples (:func:`tools.design.batch.step_responses`); the
design that ships is re-checked with python-control (``step_info``, ``stability_margins``).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import NDArray

from companion.design._poly import trim
from companion.design.params import FRONTIER_THESIS_ROLL, TwoDOFParams
from tools.design import batch

from .compensators import _gp_num

__all__ = [
    "Structure",
    "SearchSpace",
    "FeasibilityLimits",
    "Candidates",
    "FrontierResult",
    "FRONTIER_THESIS_ROLL",
    "FRONTIER_RULE",
    "feedback_margins",
    "true_roll_step_stats",
    "pareto_mask",
    "select_balanced",
    "search_frontier",
]

FRONTIER_RULE = (
    "among the designs on the Pareto front of the true roll (2 % settling time, undershoot; "
    "PM >= 45 deg, GM >= 6 dB and delay margin >= 0.5 s on K G; settling time within 1.25 x nominal under plant gain "
    "errors of -5 %, -2.5 %, +2.5 %, +5 %) that beat the thesis PI on both counts, the one that "
    "maximises the smaller of its two relative improvements (1 - ts/ts_PI, 1 - us/us_PI); "
    "parameters then rounded to 3 significant digits and re-verified with python-control"
)

class Structure(str, enum.Enum):
    """Controller structures on the front."""

    PI = "pi"
    PI_FFC = "pi-ffc"
    PI_PREFILTER = "pi+prefilter"
    PI_FFC_PREFILTER = "pi-ffc+prefilter"


@dataclass(frozen=True)
class SearchSpace:
    """Ranges of the search (all bounds inclusive).

    Attributes
    ----------
    kp : (float, float)
        Proportional gain [rad/rad] (log-uniform).
    ki_over_kp : (float, float)
        PI zero ``ki / kp`` [rad/s] (log-uniform).
    beta : (float, float)
        Compensator weight [-] for the ``pi-ffc`` structures (uniform).
    tz : (float, float)
        Pre-filter zero time constant [s] (uniform).
    tp : (float, float)
        Pre-filter pole time constant [s] (log-uniform).
    zeta : (float, float)
        Pre-filter damping [-] (uniform).
    """

    kp: tuple[float, float] = (0.05, 2.0)
    ki_over_kp: tuple[float, float] = (0.01, 0.4)
    beta: tuple[float, float] = (0.05, 1.0)
    tz: tuple[float, float] = (0.0, 8.0)
    tp: tuple[float, float] = (0.2, 8.0)
    zeta: tuple[float, float] = (0.3, 1.5)


@dataclass(frozen=True)
class FeasibilityLimits:
    """Constraints every design on the front meets.

    Attributes
    ----------
    min_phase_margin_deg : float
        On the loop ``K G`` [deg].
    min_gain_margin_db : float
        On the loop ``K G`` [dB].
    min_delay_margin_s : float
        On the loop ``K G`` [s]: what the telemetry and command link, the actuator lag and
        the sampling eat into (50 Hz loop: 0.02 s per tick; actuator 0.05 s).
    gain_errors : tuple of float
        Plant gain errors under which the true-roll step is also evaluated [-].
    max_settling_ratio : float
        Worst settling time over ``gain_errors`` divided by the nominal one [-]. Settling
        times sit on knife edges (a local extremum just inside or outside the band): the
        thesis PI settles in 18.1 s nominally and in 15.8-22.1 s under +-5 % (ratio 1.21);
        without this constraint the search happily returns designs that hover on the band
        edge and take 40 % longer after a 2.5 % gain change.
    """

    min_phase_margin_deg: float = 45.0
    min_gain_margin_db: float = 6.0
    min_delay_margin_s: float = 0.5
    gain_errors: tuple[float, ...] = (0.975, 1.025)
    max_settling_ratio: float = 1.25


@dataclass
class Candidates:
    """A set of evaluated designs, one entry per row.

    Attributes
    ----------
    params : ndarray
        ``(B, 6)``: kp, ki, beta, tz, tp, zeta.
    structure : ndarray
        ``(B,)`` of :class:`Structure` values (str).
    settling_time_s, undershoot_pct, overshoot_pct : ndarray
        True-roll unit-step figures on the nominal plant [s], [%], [%].
    worst_settling_time_s, worst_undershoot_pct : ndarray
        Worst over the nominal plant and the plant gain errors evaluated [s], [%].
    phase_margin_deg, gain_margin_db, delay_margin_s : ndarray
        Margins of ``K G`` on the search grid [deg], [dB], [s].
    """

    params: NDArray[np.float64]
    structure: NDArray[np.str_]
    settling_time_s: NDArray[np.float64]
    undershoot_pct: NDArray[np.float64]
    overshoot_pct: NDArray[np.float64]
    phase_margin_deg: NDArray[np.float64]
    gain_margin_db: NDArray[np.float64]
    delay_margin_s: NDArray[np.float64]
    worst_settling_time_s: NDArray[np.float64]
    worst_undershoot_pct: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.params.shape[0])

    def take(self, idx: NDArray[np.int64] | NDArray[np.bool_]) -> Candidates:
        """The rows ``idx``."""
        return Candidates(
            params=self.params[idx], structure=self.structure[idx],
            settling_time_s=self.settling_time_s[idx], undershoot_pct=self.undershoot_pct[idx],
            overshoot_pct=self.overshoot_pct[idx], phase_margin_deg=self.phase_margin_deg[idx],
            gain_margin_db=self.gain_margin_db[idx], delay_margin_s=self.delay_margin_s[idx],
            worst_settling_time_s=self.worst_settling_time_s[idx],
            worst_undershoot_pct=self.worst_undershoot_pct[idx],
        )

    @staticmethod
    def concat(parts: list[Candidates]) -> Candidates:
        """Rows of several sets, in order."""
        def cat(name: str) -> NDArray:
            return np.concatenate([getattr(p, name) for p in parts])
        return Candidates(
            params=np.vstack([p.params for p in parts]), structure=cat("structure"),
            settling_time_s=cat("settling_time_s"), undershoot_pct=cat("undershoot_pct"),
            overshoot_pct=cat("overshoot_pct"), phase_margin_deg=cat("phase_margin_deg"),
            gain_margin_db=cat("gain_margin_db"), delay_margin_s=cat("delay_margin_s"),
            worst_settling_time_s=cat("worst_settling_time_s"), worst_undershoot_pct=cat("worst_undershoot_pct"),
        )

    def design(self, i: int) -> TwoDOFParams:
        """Row ``i`` as :class:`TwoDOFParams`."""
        kp, ki, beta, tz, tp, zeta = (float(v) for v in self.params[i])
        return TwoDOFParams(kp=kp, ki=ki, beta=beta, tz=tz, tp=tp, zeta=zeta)


@dataclass
class FrontierResult:
    """Output of :func:`search_frontier`.

    Attributes
    ----------
    evaluated : Candidates
        Every feasible design evaluated.
    front : Candidates
        The non-dominated designs over all structures, nominal plant (sorted by settling time).
    fronts : dict of str to Candidates
        The nominal non-dominated designs of each structure alone.
    selected : int or None
        Row of ``front`` chosen by :data:`FRONTIER_RULE` (None when none beats the reference).
    reference : (float, float)
        The reference design's nominal (settling [s], undershoot [%]) on the search grid.
    n_screened : int
        Designs whose margins were checked.
    """

    evaluated: Candidates
    front: Candidates
    fronts: dict[str, Candidates]
    selected: int | None
    reference: tuple[float, float]
    n_screened: int


def _plant_polys(plant: ct.TransferFunction) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    num = trim(plant.num[0][0])
    den = trim(plant.den[0][0])
    return num, den, _gp_num(num, 1.0)


def feedback_margins(kp: NDArray[np.float64], ki: NDArray[np.float64], beta: NDArray[np.float64],
                     plant: ct.TransferFunction, w_rad_s: NDArray[np.float64] | None = None
                     ) -> tuple[batch.BatchMargins, NDArray[np.bool_]]:
    """Margins of ``K G`` for a stack of ``pi-ffc`` feedback designs, and whether each is sound.

    Parameters
    ----------
    kp, ki, beta : ndarray
        ``(B,)`` gains [rad/rad], [1/s] and compensator weights [-].
    plant : control.TransferFunction
    w_rad_s : ndarray, optional
        Frequency grid [rad/s] (default 2000 points, 1e-3 to 1e2).

    Returns
    -------
    margins : BatchMargins
    sound : ndarray of bool
        Controller stable apart from its integrator and closed loop stable.
    """
    num, den, dnum = _plant_polys(plant)
    nc = np.stack([kp, ki], axis=1)
    k_den = batch.polyadd(np.polymul([1.0, 0.0], den), batch.polymul(nc, beta[:, None] * dnum[None, :]))
    char = batch.polyadd(k_den, batch.polymul(nc, num))
    w = np.geomspace(1e-3, 1e2, 2000) if w_rad_s is None else w_rad_s
    m = batch.margins(batch.polymul(nc, num), k_den, w)
    ctrl_ok = batch.max_real_part(k_den[:, :-1]) < 0.0  # den_k = s (...): its constant is exactly 0
    cl_ok = batch.max_real_part(char) < 0.0
    return m, ctrl_ok & cl_ok


def true_roll_step_stats(params: NDArray[np.float64], plant: ct.TransferFunction, *,
                         plant_gain: float = 1.0, dt_s: float = 0.05, t_end_s: float = 150.0
                         ) -> batch.StepStats:
    """True-roll unit-step figures of a stack of designs (closed loops assumed stable).

    Parameters
    ----------
    params : ndarray
        ``(B, 6)``: kp, ki, beta, tz, tp, zeta; ``tp = 0`` rows have no pre-filter.
    plant : control.TransferFunction
        The model K is designed on; the aircraft is ``plant_gain`` times it.
    plant_gain : float
        Gain error of the aircraft [-].
    dt_s, t_end_s : float
        Sample grid [s].
    """
    num, den, dnum = _plant_polys(plant)
    p = np.atleast_2d(params)
    nc = p[:, :2]
    char = batch.polyadd(np.polymul([1.0, 0.0], den),
                         batch.polymul(nc, batch.polyadd(p[:, 2:3] * dnum[None, :], plant_gain * num)))
    num_t = plant_gain * batch.polymul(nc, num)
    n = int(round(t_end_s / dt_s)) + 1
    ts = np.empty(p.shape[0])
    us = np.empty(p.shape[0])
    os_ = np.empty(p.shape[0])
    rt = np.empty(p.shape[0])
    no_f = p[:, 4] == 0.0
    for mask in (no_f, ~no_f):
        if not mask.any():
            continue
        nt, ch = num_t[mask], char[mask]
        if not no_f[mask][0]:
            tz, tp, zeta = p[mask, 3], p[mask, 4], p[mask, 5]
            nt = batch.polymul(nt, np.stack([tz, np.ones_like(tz)], axis=1))
            ch = batch.polymul(ch, np.stack([tp * tp, 2.0 * zeta * tp, np.ones_like(tp)], axis=1))
        y = batch.step_responses(nt, ch, dt_s, n)
        s = batch.step_stats(y, dt_s)
        ts[mask], us[mask], os_[mask], rt[mask] = s.settling_time_s, s.undershoot_pct, s.overshoot_pct, s.rise_time_s
    return batch.StepStats(settling_time_s=ts, undershoot_pct=us, overshoot_pct=os_, rise_time_s=rt)


def pareto_mask(settling_time_s: NDArray[np.float64], undershoot_pct: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Non-dominated rows for minimising both objectives (ties: the first of equal points)."""
    ts = np.asarray(settling_time_s, dtype=float)
    us = np.asarray(undershoot_pct, dtype=float)
    order = np.lexsort((us, ts))
    keep = np.zeros(ts.size, dtype=bool)
    best = math.inf
    for i in order:
        if np.isfinite(ts[i]) and us[i] < best:
            keep[i] = True
            best = us[i]
    return keep


def select_balanced(settling_time_s: NDArray[np.float64], undershoot_pct: NDArray[np.float64],
                    reference: tuple[float, float]) -> int | None:
    """Row that maximises ``min(1 - ts / ts_ref, 1 - us / us_ref)`` among those beating the reference on both.

    Returns None when no row is better on both counts.
    """
    ts = np.asarray(settling_time_s, dtype=float)
    us = np.asarray(undershoot_pct, dtype=float)
    score = np.minimum(1.0 - ts / reference[0], 1.0 - us / reference[1])
    score = np.where((ts < reference[0]) & (us < reference[1]), score, -np.inf)
    if not np.isfinite(score).any():
        return None
    return int(np.argmax(score))


def _structure_of(p: NDArray[np.float64]) -> NDArray[np.str_]:
    has_f = p[:, 4] > 0.0
    has_c = p[:, 2] > 0.0
    out = np.where(has_f, np.where(has_c, Structure.PI_FFC_PREFILTER.value, Structure.PI_PREFILTER.value),
                   np.where(has_c, Structure.PI_FFC.value, Structure.PI.value))
    return out.astype(str)


def _sample(rng: np.random.Generator, n: int, space: SearchSpace, structure: Structure) -> NDArray[np.float64]:
    def logu(lo_hi: tuple[float, float]) -> NDArray[np.float64]:
        return np.exp(rng.uniform(math.log(lo_hi[0]), math.log(lo_hi[1]), n))

    kp = logu(space.kp)
    ki = kp * logu(space.ki_over_kp)
    with_c = structure in (Structure.PI_FFC, Structure.PI_FFC_PREFILTER)
    with_f = structure in (Structure.PI_PREFILTER, Structure.PI_FFC_PREFILTER)
    beta = rng.uniform(*space.beta, n) if with_c else np.zeros(n)
    tz = rng.uniform(*space.tz, n) if with_f else np.zeros(n)
    tp = logu(space.tp) if with_f else np.zeros(n)
    zeta = rng.uniform(*space.zeta, n) if with_f else np.ones(n)
    return np.stack([kp, ki, beta, tz, tp, zeta], axis=1)


def _perturb(rng: np.random.Generator, p: NDArray[np.float64], scale: float, space: SearchSpace) -> NDArray[np.float64]:
    q = p.copy()
    q[:, 0] *= np.exp(rng.normal(0.0, scale, len(q)))
    q[:, 1] *= np.exp(rng.normal(0.0, scale, len(q)))
    c = q[:, 2] > 0.0
    q[c, 2] = np.clip(q[c, 2] + rng.normal(0.0, scale * 0.5, int(c.sum())), space.beta[0], space.beta[1])
    f = q[:, 4] > 0.0
    nf = int(f.sum())
    q[f, 3] = np.clip(q[f, 3] + rng.normal(0.0, scale * 2.0, nf), space.tz[0], space.tz[1])
    q[f, 4] = np.clip(q[f, 4] * np.exp(rng.normal(0.0, scale, nf)), space.tp[0], space.tp[1])
    q[f, 5] = np.clip(q[f, 5] + rng.normal(0.0, scale * 0.5, nf), space.zeta[0], space.zeta[1])
    return q


def _evaluate(p: NDArray[np.float64], plant: ct.TransferFunction, limits: FeasibilityLimits,
              dt_s: float, t_end_s: float) -> Candidates:
    m, sound = feedback_margins(p[:, 0], p[:, 1], p[:, 2], plant)
    ok = (sound & (m.phase_margin_deg >= limits.min_phase_margin_deg)
          & (m.gain_margin_db >= limits.min_gain_margin_db) & (m.delay_margin_s >= limits.min_delay_margin_s))
    q = p[ok]
    s = true_roll_step_stats(q, plant, dt_s=dt_s, t_end_s=t_end_s)
    worst_ts, worst_us = s.settling_time_s.copy(), s.undershoot_pct.copy()
    for g in limits.gain_errors:
        sg = true_roll_step_stats(q, plant, plant_gain=g, dt_s=dt_s, t_end_s=t_end_s)
        worst_ts = np.maximum(worst_ts, sg.settling_time_s)
        worst_us = np.maximum(worst_us, sg.undershoot_pct)
    robust = np.isfinite(worst_ts) & (worst_ts <= limits.max_settling_ratio * s.settling_time_s)
    return Candidates(
        params=q[robust], structure=_structure_of(q[robust]), settling_time_s=s.settling_time_s[robust],
        undershoot_pct=s.undershoot_pct[robust], overshoot_pct=s.overshoot_pct[robust],
        phase_margin_deg=m.phase_margin_deg[ok][robust], gain_margin_db=m.gain_margin_db[ok][robust],
        delay_margin_s=m.delay_margin_s[ok][robust], worst_settling_time_s=worst_ts[robust],
        worst_undershoot_pct=worst_us[robust],
    )


def _spread(idx: NDArray[np.int64], ts: NDArray[np.float64], cap: int) -> NDArray[np.int64]:
    # At most ``cap`` of the rows ``idx``, evenly spaced along the front (sorted by settling time).
    if idx.size <= cap:
        return idx
    order = idx[np.argsort(ts[idx])]
    return order[np.unique(np.linspace(0, order.size - 1, cap).round().astype(int))]


def search_frontier(
    plant: ct.TransferFunction,
    *,
    reference_design: tuple[float, ...] = (0.223, 0.0143, 0.0, 0.0, 0.0, 1.0),
    n_initial: int = 4000,
    n_rounds: int = 8,
    n_children: int = 6,
    max_parents: int = 80,
    space: SearchSpace | None = None,
    limits: FeasibilityLimits | None = None,
    dt_s: float = 0.05,
    t_end_s: float = 120.0,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> FrontierResult:
    """Search the four structures for the Pareto front of true-roll settling time against undershoot.

    Parameters
    ----------
    plant : control.TransferFunction
        The roll model (thesis-roll).
    reference_design : tuple of float
        The design to beat (kp, ki, beta, tz, tp, zeta): by default the thesis PI, whose true
        roll settles in 18.14 s with 35.86 % undershoot (python-control); it is evaluated on
        the search's grid, so the comparison is like for like.
    n_initial : int
        Random designs per structure in the first round.
    n_rounds : int
        Refinement rounds (the perturbation scale shrinks by 0.7 per round).
    n_children : int
        Perturbed children per parent per round.
    max_parents : int
        Cap on the parents taken from each structure's front per round (spread along it).
    space : SearchSpace, optional
    limits : FeasibilityLimits, optional
    dt_s, t_end_s : float
        Step-response grid [s].
    seed : int
        Random seed (the search is deterministic for a given seed).
    progress : callable, optional
        Called with a short text after each round.

    Returns
    -------
    FrontierResult
    """
    space = space or SearchSpace()
    limits = limits or FeasibilityLimits()
    rng = np.random.default_rng(seed)
    say = progress or (lambda _msg: None)

    def evaluate(p: NDArray[np.float64]) -> Candidates:
        return _evaluate(p, plant, limits, dt_s, t_end_s)

    pool = Candidates.concat([evaluate(_sample(rng, n_initial, space, st)) for st in Structure])
    n_screened = n_initial * len(Structure)
    say(f"round 0/{n_rounds}: {len(pool)} feasible of {n_screened} screened")
    for rnd in range(1, n_rounds + 1):
        scale = 0.3 * 0.7 ** (rnd - 1)
        parents = []
        for st in Structure:
            sel = np.nonzero(pool.structure == st.value)[0]
            if sel.size:
                nom = sel[pareto_mask(pool.settling_time_s[sel], pool.undershoot_pct[sel])]
                parents.append(_spread(nom, pool.settling_time_s, max_parents))
        if parents:
            kids = _perturb(rng, np.repeat(pool.params[np.concatenate(parents)], n_children, axis=0), scale, space)
            n_screened += len(kids)
            pool = Candidates.concat([pool, evaluate(kids)])
        n_front = int(pareto_mask(pool.settling_time_s, pool.undershoot_pct).sum())
        say(f"round {rnd}/{n_rounds}: {len(pool)} feasible of {n_screened} screened, {n_front} on the front")
    fronts = {}
    for st in Structure:
        sel = np.nonzero(pool.structure == st.value)[0]
        i = sel[pareto_mask(pool.settling_time_s[sel], pool.undershoot_pct[sel])]
        fronts[st.value] = pool.take(i[np.argsort(pool.settling_time_s[i])])
    i = np.nonzero(pareto_mask(pool.settling_time_s, pool.undershoot_pct))[0]
    front = pool.take(i[np.argsort(pool.settling_time_s[i])])
    ref = true_roll_step_stats(np.asarray(reference_design, dtype=float)[None, :], plant, dt_s=dt_s, t_end_s=t_end_s)
    reference = (float(ref.settling_time_s[0]), float(ref.undershoot_pct[0]))
    selected = select_balanced(front.settling_time_s, front.undershoot_pct, reference)
    return FrontierResult(evaluated=pool, front=front, fronts=fronts, selected=selected,
                          reference=reference, n_screened=n_screened)
