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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Candidate", "Choice", "closed_loop_step", "choose", "SETTLE_BAND", "FAILED_S"]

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


def _padé(delay_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.array([-delay_s / 2, 1.0]), np.array([delay_s / 2, 1.0])


def closed_loop_step(kp: float, ki: float, num: tuple[float, ...], den: tuple[float, ...], tau_s: float,
                     delay_s: float = LOOP_DELAY_S, horizon_s: float = HORIZON_S) -> LoopFigures:
    """The unit step of the PI ``kp + ki/s`` closing the loop on ``num/den`` behind lag and delay."""
    from scipy import signal  # offline tool: scipy's LTI simulation

    pn, pd = np.asarray(num, float), np.asarray(den, float)
    if tau_s > 0:
        pd = np.polymul(pd, [tau_s, 1.0])
    dn, dd = _padé(delay_s)
    gn, gd = np.polymul(pn, dn), np.polymul(pd, dd)
    ln, ld = np.polymul([kp, ki], gn), np.polymul([1.0, 0.0], gd)
    cn, cd = ln, np.polyadd(ld, ln)
    poles = np.roots(cd)
    if not np.all(poles.real < -1e-9):
        return LoopFigures(False, math.inf, math.inf, math.nan)
    t = np.linspace(0.0, horizon_s, int(horizon_s / 0.02) + 1)
    # exact at the samples for a step (held constant): the zero-order-hold discretisation, filtered
    dnum, dden, _dt = signal.cont2discrete((cn, cd), 0.02, method="zoh")
    y = np.asarray(signal.lfilter(np.ravel(dnum), dden, np.ones(len(t))), float)
    out = np.nonzero(np.abs(y - 1.0) > SETTLE_BAND)[0]
    settle = 0.0 if out.size == 0 else (math.inf if out[-1] == len(t) - 1 else float(t[out[-1] + 1]))
    return LoopFigures(True, settle, max(0.0, float(np.max(y)) - 1.0), float(y[-1]))


def choose(cands: list[Candidate]) -> Choice:
    """Choose among ``cands`` (see the module docstring)."""
    from companion.design.pi_rule import design_pi_ffc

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
        worst[i] = max(f.score_s for f in (table[i][j] for j in plausible) if f is not None)
    best_worst = min(worst[i] for i in plausible)
    tied = [i for i in plausible if worst[i] <= best_worst + TIE_S]
    pick = min(tied, key=lambda i: (cands[i].n_params, -cands[i].vaf_validation_pct))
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
    return Choice(pick, d[0] if d else None, d[1] if d else "", worst, table, plausible, warnings, why)
