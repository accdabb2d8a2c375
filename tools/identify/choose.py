"""Choosing the model by what matters: the controller designed on it must hold the aircraft.

Held-out fit alone cannot choose among roll models: on a short record several shapes fit the data
about as well and differ where the data says little (slow drift, high frequency), exactly where a
controller designed on them lives or dies (a relative-degree-1 fit with no actuator lag lets the
tuning rule put its crossover at 100 rad/s). So :func:`choose` treats every candidate that fits the
held-out data well as a possible truth, and for each candidate:

1. designs the companion's default controller for a model file on it, as the flight does at start-up
   (:func:`companion.design.pi_rule.design_pi_ffc`: the tuning rule's PI, phase margin
   60 deg);
   on the model as the loop sees it (:func:`as_seen_by_the_loop`: the written model);
2. simulates that loop's step response on every plausible candidate (itself included), each behind
   its actuator lag and the loop's sample delay (one 20 ms step plus the zero-order hold's half step,
   a first-order Padé), and reads the settling time into the :data:`SETTLE_BAND` band, the overshoot,
   and whether it is stable;
3. scores the candidate by the worst of those (settling time; an unstable or never-settling loop, or
   overshoot beyond :data:`MAX_OVERSHOOT`, counts as :data:`FAILED_S`).

The candidate with the best worst case wins (fewer parameters on a tie within :data:`TIE_S`). When even
the winner fails on some plausible candidate, or the plausible candidates' controllers disagree by more
than :data:`DISAGREE_RATIO`, the record was too short or too small to tell: a warning says so.

The same is done for the ``pid`` kind (:func:`companion.design.pi_rule.design_pid`: the PID rule, the
derivative on the measured roll, the proportional part on ``b r - y``). The PI is the default and
stays unless it is slow where the PID is not: when the PI's best worst case is beyond
:data:`PI_SLOW_S` (a slow roll subsidence caps a PI's crossover) and the PID's best worst case is
at least :data:`PID_RATIO` times shorter, holding EVERY plausible model within
:data:`PID_MAX_OVERSHOOT`. A PID that fails on some plausible model is never chosen: where the
record cannot tell the models apart, the derivative is the riskier bet (the JSBSim F-15: every
candidate's PI and PID fails on some plausible model; its PI flies, its PID does not). The file then
says ``controller = "pid"`` and the companion flies that kind for it by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Candidate", "Choice", "closed_loop_step", "pid_loop_step", "choose", "SETTLE_BAND", "FAILED_S",
           "PI_SLOW_S", "PID_RATIO", "PID_MAX_OVERSHOOT"]

SETTLE_BAND = 0.05
"""Settled: within 5 % of the step (1 deg of a 20 deg bank)."""
MAX_OVERSHOOT = 0.4
FAILED_S = 1e3
TIE_S = 0.5
DISAGREE_RATIO = 2.0
HORIZON_S = 60.0
LOOP_DELAY_S = 0.03  # one 50 Hz control step and the zero-order hold's half step
PLAUSIBLE_POINTS = 5.0  # held-out VAF within this many points of the best
PLAUSIBLE_MIN_VAF = 80.0
PI_SLOW_S = 10.0
"""The PI's worst-case settling [s] beyond which the PID is considered (the 12 s a 20 deg bank should
take at most, less a margin for what the linear simulation leaves out)."""
PID_RATIO = 2.0
"""The PID replaces the PI only if its worst case is at least this many times shorter."""
PID_MAX_OVERSHOOT = 0.2
"""... and it overshoots no plausible model by more than this (a 20 deg bank: 24 deg)."""


@dataclass(frozen=True)
class Candidate:
    """One fitted model: the airframe ``num/den`` (deg per deg), the actuator lag it was fitted behind."""

    label: str
    num: tuple[float, ...]
    den: tuple[float, ...]
    tau_s: float
    vaf_validation_pct: float
    n_params: int

    def as_seen(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """:func:`as_seen_by_the_loop` of this candidate."""
        return as_seen_by_the_loop(self.num, self.den, self.tau_s)


def as_seen_by_the_loop(num: tuple[float, ...], den: tuple[float, ...], tau_s: float,
                        delay_s: float = LOOP_DELAY_S) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Roll per COMMANDED aileron as a 50 Hz loop sees it: the airframe behind the actuator lag and the
    loop's delay, the delay written as a lag of the same time (so a design that sees only the model, as
    the companion's does, knows both; a lag, not a Padé zero, so the model stays minimum-phase)."""
    d = np.polymul(np.asarray(den, float), [delay_s, 1.0])
    if tau_s > 0:
        d = np.polymul(d, [tau_s, 1.0])
    return tuple(float(x) for x in num), tuple(float(x) for x in d)


@dataclass(frozen=True)
class LoopFigures:
    stable: bool
    settling_s: float
    overshoot: float
    final: float

    @property
    def score_s(self) -> float:
        ok = self.stable and self.overshoot <= MAX_OVERSHOOT and math.isfinite(self.settling_s)
        return self.settling_s if ok else FAILED_S


@dataclass(frozen=True)
class Choice:
    """The chosen candidate's index, its controller, the cross-simulation table and the verdict."""

    index: int
    gains: dict[str, float] | None
    design: str
    worst: list[float]  # per candidate: its controller's worst settling over the plausible set [s]
    table: list[list[LoopFigures | None]]  # [controller i][plant j]
    plausible: list[int]
    warnings: list[str]
    why: str
    kind: str = "pi-ffc"  # the controller kind the model was chosen with (what the file asks the companion to fly)
    worst_pid: list[float] | None = None  # per candidate: the PID's worst settling over the plausible set [s]


def _padé(delay_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.array([-delay_s / 2, 1.0]), np.array([delay_s / 2, 1.0])


def _loop_step(cn: NDArray[np.float64], crn: NDArray[np.float64], cd: NDArray[np.float64],
               num: tuple[float, ...], den: tuple[float, ...], tau_s: float, delay_s: float,
               horizon_s: float) -> LoopFigures:
    """The unit step of the two-input controller ``U = (crn R - cn Y) / cd`` closing the loop on
    ``num/den`` behind lag and delay (``crn = cn``: the whole controller on the error)."""
    from scipy import signal  # offline tool: scipy's LTI simulation

    pn, pd = np.asarray(num, float), np.asarray(den, float)
    if tau_s > 0:
        pd = np.polymul(pd, [tau_s, 1.0])
    dn, dd = _padé(delay_s)
    gn, gd = np.polymul(pn, dn), np.polymul(pd, dd)
    yn, yd = np.polymul(gn, crn), np.polyadd(np.polymul(gd, cd), np.polymul(gn, cn))
    poles = np.roots(yd)
    if not np.all(poles.real < -1e-9):
        return LoopFigures(False, math.inf, math.inf, math.nan)
    t = np.linspace(0.0, horizon_s, int(horizon_s / 0.02) + 1)
    # exact at the samples for a step (held constant): the zero-order-hold discretisation, filtered
    dnum, dden, _dt = signal.cont2discrete((yn, yd), 0.02, method="zoh")
    y = np.asarray(signal.lfilter(np.ravel(dnum), dden, np.ones(len(t))), float)
    out = np.nonzero(np.abs(y - 1.0) > SETTLE_BAND)[0]
    settle = 0.0 if out.size == 0 else (math.inf if out[-1] == len(t) - 1 else float(t[out[-1] + 1]))
    return LoopFigures(True, settle, max(0.0, float(np.max(y)) - 1.0), float(y[-1]))


def closed_loop_step(kp: float, ki: float, num: tuple[float, ...], den: tuple[float, ...], tau_s: float,
                     delay_s: float = LOOP_DELAY_S, horizon_s: float = HORIZON_S) -> LoopFigures:
    """The unit step of the PI ``kp + ki/s`` closing the loop on ``num/den`` behind lag and delay."""
    c = np.array([kp, ki])
    return _loop_step(c, c, np.array([1.0, 0.0]), num, den, tau_s, delay_s, horizon_s)


def pid_loop_step(p: dict[str, float], num: tuple[float, ...], den: tuple[float, ...], tau_s: float,
                  delay_s: float = LOOP_DELAY_S, horizon_s: float = HORIZON_S) -> LoopFigures:
    """The unit step of ``pid`` (its parameters ``kp ki kd tf_s b``: the PID on the measured roll, the
    set-point through ``b kp + ki/s``, as the companion flies it) on ``num/den`` behind lag and delay."""
    from companion.design.pi_rule import pid_polys

    cn, cd = pid_polys(p["kp"], p["ki"], p["kd"], p["tf_s"])
    crn = np.asarray(np.polymul([p["b"] * p["kp"], p["ki"]], [p["tf_s"], 1.0]), float)  # (b kp + ki/s) over the PID's denominator
    return _loop_step(cn, crn, cd, num, den, tau_s, delay_s, horizon_s)


def saturated_step(kind: str, params: dict[str, float], design: tuple[tuple[float, ...], tuple[float, ...]],
                   plant: tuple[tuple[float, ...], tuple[float, ...]], u_limit_rad: float,
                   amplitude_rad: float = math.radians(20.0), dt_s: float = 0.02,
                   horizon_s: float = HORIZON_S) -> LoopFigures:
    """The step of ``amplitude_rad`` of the companion's own controller (``kind`` with ``params``, built
    for the ``design`` model as the flight builds it, its aileron clipped at ``u_limit_rad``) on the
    ``plant`` model as the loop sees it (both ``(num, den)``), sampled at ``dt_s``: what the linear
    simulation leaves out is the aileron's limit, where a high-gain design turns bang-bang."""
    from companion.controller import ControllerSpec, build_controller
    from companion.design.models import RollModel
    from companion.model_check import step_response

    spec = ControllerSpec(kind, RollModel("design", *design), params)
    settle, peak = step_response(lambda: build_controller(spec, dt_s, u_limit_rad=u_limit_rad),
                                 RollModel("plant", *plant), dt_s, amplitude_rad=amplitude_rad, horizon_s=horizon_s)
    if not math.isfinite(peak):
        return LoopFigures(False, math.inf, math.inf, math.nan)
    return LoopFigures(True, settle, max(0.0, peak - 1.0), math.nan)


def _worst(table_row: list[LoopFigures | None], plausible: list[int], max_overshoot: float) -> float:
    def score(f: LoopFigures) -> float:
        return f.score_s if f.overshoot <= max_overshoot else FAILED_S
    return max(score(f) for f in (table_row[j] for j in plausible) if f is not None)


def choose(cands: list[Candidate], u_limit_rad: float = math.radians(20.0)) -> Choice:
    """Choose among ``cands`` (see the module docstring); ``u_limit_rad`` is the aileron's limit the
    PID is checked at."""
    from companion.design.pi_rule import design_pi_ffc, design_pid
    from companion.model_check import SETTLED_FOR_S

    top = max(c.vaf_validation_pct for c in cands)
    plausible = [i for i, c in enumerate(cands)
                 if c.vaf_validation_pct >= max(PLAUSIBLE_MIN_VAF, top - PLAUSIBLE_POINTS)]
    if not plausible:
        plausible = [int(np.argmax([c.vaf_validation_pct for c in cands]))]
    designs: dict[int, tuple[dict[str, float], str] | None] = {}
    for i in plausible:
        try:
            designs[i] = design_pi_ffc(*cands[i].as_seen())
        except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
            designs[i] = None
    table: list[list[LoopFigures | None]] = [[None] * len(cands) for _ in cands]
    worst = [FAILED_S] * len(cands)
    for i in plausible:
        d = designs[i]
        if d is None:
            continue
        kp, ki = d[0]["kp"], d[0]["ki"]
        for j in plausible:
            table[i][j] = closed_loop_step(kp, ki, cands[j].num, cands[j].den, cands[j].tau_s)
        worst[i] = _worst(table[i], plausible, MAX_OVERSHOOT)
    best_worst = min(worst[i] for i in plausible)
    tied = [i for i in plausible if worst[i] <= best_worst + TIE_S]
    pick = min(tied, key=lambda i: (cands[i].n_params, -cands[i].vaf_validation_pct))
    # the PID, only where the PI is slow (see the module docstring)
    worst_pid: list[float] | None = None
    pid_designs: dict[int, tuple[dict[str, float], str]] = {}
    if best_worst > PI_SLOW_S:
        worst_pid = [FAILED_S] * len(cands)
        for i in plausible:
            try:
                pid_designs[i] = design_pid(*cands[i].as_seen())
            except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
                continue
            row = [pid_loop_step(pid_designs[i][0], cands[j].num, cands[j].den, cands[j].tau_s) if j in plausible
                   else None for j in range(len(cands))]
            worst_pid[i] = _worst(row, plausible, PID_MAX_OVERSHOOT)
        # the linear verdict first (cheap), then the best few with the aileron's limit (the flight's
        # controller on each plausible model): the first that still holds them all wins
        order = sorted((i for i in plausible if worst_pid[i] * PID_RATIO <= worst[pick] and worst_pid[i] < FAILED_S),
                       key=lambda i: (worst_pid[i], cands[i].n_params))
        need_s = worst[pick] / PID_RATIO  # a PID slower than this on any plausible model is not taken
        for i in order:
            sat = 0.0
            for j in plausible:  # stops at the first model it does not hold fast enough
                f = saturated_step("pid", pid_designs[i][0], cands[i].as_seen(), cands[j].as_seen(), u_limit_rad,
                                   horizon_s=need_s + SETTLED_FOR_S + 0.1)
                sat = max(sat, f.score_s if f.overshoot <= PID_MAX_OVERSHOOT else FAILED_S)
                if sat > need_s:
                    break
            if sat > need_s:
                continue
            among = (f"{len(plausible)} plausible models (held-out VAF within {PLAUSIBLE_POINTS:g} points of the best "
                     f"{top:.2f} %)")
            why = (f"the PI's best worst-case settling over the {among} is {worst[pick]:.3g} s (beyond "
                   f"{PI_SLOW_S:g} s); this model's PID holds them all within {worst_pid[i]:.3g} s and "
                   f"{100 * PID_MAX_OVERSHOOT:g} % overshoot, {sat:.3g} s with the aileron's "
                   f"{math.degrees(u_limit_rad):.3g} deg limit: the file asks for pid")
            return Choice(i, pid_designs[i][0], pid_designs[i][1], worst, table, plausible, [], why,
                          kind="pid", worst_pid=worst_pid)
    warnings = []
    if worst[pick] >= FAILED_S:
        warnings.append("no candidate's controller holds every plausible model: the record cannot tell them apart "
                        "(fly a longer or larger excitation)")
    else:
        good = [worst[i] for i in plausible if worst[i] < FAILED_S]
        if len(good) < len(plausible) or max(good) > DISAGREE_RATIO * worst[pick]:
            n_bad = len(plausible) - len(good)
            if n_bad:
                warnings.append(f"{n_bad} of {len(plausible)} plausible models give a controller that fails on another "
                                "plausible model; the chosen one holds them all")
    d = designs.get(pick)
    among = f"{len(plausible)} plausible models (held-out VAF within {PLAUSIBLE_POINTS:g} points of the best {top:.2f} %)"
    if worst[pick] >= FAILED_S:
        why = (f"no candidate's controller settles on every one of the {among}: the one with the fewest "
               "parameters")
    else:
        why = (f"its controller's worst settling over the {among} is {worst[pick]:.3g} s, the best"
               + (" (fewest parameters among those within 0.5 s)" if len(tied) > 1 else ""))
    if worst_pid is not None:
        best_pid = min(worst_pid[i] for i in plausible)
        why += (f"; the PI is slow (beyond {PI_SLOW_S:g} s), but no PID holds every plausible model "
                f"{PID_RATIO:g}x faster with the aileron's limit (best linear worst case: "
                + ("fails" if best_pid >= FAILED_S else f"{best_pid:.3g} s") + "): pi-ffc")
    return Choice(pick, d[0] if d else None, d[1] if d else "", worst, table, plausible, warnings, why,
                  worst_pid=worst_pid)
