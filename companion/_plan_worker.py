"""The planner's solver process: :func:`main` in a fork of the flight process (else ``python -m companion._plan_worker``), one per flight, spoken to over its pipes.

The flight process never imports the LP solver (HiGHS holds the GIL while it solves, and it and
its model cost memory): it writes a request to this process's stdin and reads the plan from its
stdout when it is there, flying the previous plan and its feedback in the meantime
(:mod:`companion.plan_control`). Messages are :mod:`marshal` dicts of plain floats, lists and
strings, each after a 4-byte little-endian length.

The first message builds the planner (``num``, ``den``, ``settings``) and chooses the settling
time a step of ``amplitude`` (30 deg) is planned for (:func:`choose_settle_s`, which solves no LP
at a settling time Middleton's bound rules out); the answer carries it and the plan of a
unit step from rest (the shape the flight flies for the first ticks after a reference jump, while
the solve for the jump runs: the plan of a step of ``first``, the step the flight expects, scaled).
Then each request is one :meth:`RollPlanner.solve`, planned for the settling time of its leg's size
(:class:`SettleTable`: a step smaller than 30 deg has more of the actuator to itself and may settle
sooner; each size searched once); a plan that cannot settle by that time is solved again with
1.25 x the time (at most four times).
"""

from __future__ import annotations

import gc
import marshal
import math
import struct
import sys
from typing import IO, Any

import numpy as np

from protocol.process import leave_pinned_cpu

__all__ = ["read_msg", "write_msg", "choose_settle_s", "undershoot_floor", "unstable_zeros", "SettleTable", "main"]

SETTLE_GRID_S = (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0,
                 11.0, 12.0, 13.0, 14.0, 15.0, 17.0, 20.0)
"""The settling times [s] :func:`choose_settle_s` tries, shortest first."""


def read_msg(f: IO[bytes]) -> Any:
    """One message, or None at the end of the stream."""
    head = f.read(4)
    if len(head) < 4:
        return None
    (n,) = struct.unpack("<I", head)
    body = f.read(n)
    if len(body) < n:
        return None
    return marshal.loads(body)


def write_msg(f: IO[bytes], msg: Any) -> None:
    body = marshal.dumps(msg)
    f.write(struct.pack("<I", len(body)) + body)
    f.flush()


SKIP_MARGIN = 0.7
"""With ``skip``, :func:`choose_settle_s` solves no LP at a settling time where this times
:func:`undershoot_floor` is still above the budget. The floor bounds the LP's own samples, the
solver's tolerances included (so no margin is needed for the roll between samples, which the LP
does not count); the LP's undershoot has been found at 1.0002x the floor with an actuator without
limits and at 1.3x and more with Table 2.1.2's. The factor would let a settling time that can pass
be skipped only if the floor were more than 40 % too high."""

_LP_TOL = 1e-7
"""HiGHS's primal feasibility tolerance (its default, which the planner keeps): how far a returned
plan may be off each of its rows."""


def unstable_zeros(planner: Any) -> list[float]:
    """The real zeros ``zeta > 1`` of the planner's sampled model ``(Ad, Bd, C)`` (the plant behind its
    actuator lag, zero-order hold at the plan's period): each makes a step pay an undershoot.

    With ``C Bd != 0`` (the roll one sample after a held aileron) the zeros are the non-zero
    eigenvalues of ``Ad - Bd C Ad / (C Bd)``, whose range lies in ``ker C``. A zero on a pole of
    ``Ad`` (a cancelled factor) is no zero of the transfer function and is left out; complex and
    negative zeros (the sampling's own, near -1) give no bound of this simple form and are left out.
    """
    ad, bd, c = planner.ad, planner.bd, planner.c
    cb = float(c @ bd)
    if not math.isfinite(cb) or abs(cb) <= 1e-8 * float(np.linalg.norm(c) * np.linalg.norm(bd)):
        return []
    zeros = np.linalg.eigvals(ad - np.outer(bd, c @ ad) / cb)
    poles = np.linalg.eigvals(ad)
    out = []
    for z in zeros:
        if abs(z.imag) > 1e-9 * abs(z) or z.real <= 1.0 + 1e-9:
            continue
        if np.min(np.abs(poles - z.real)) <= 1e-6 * z.real:
            continue
        out.append(float(z.real))
    return out


def undershoot_floor(planner: Any, amplitude_rad: float, settle_s: float,
                     zeros: list[float] | None = None) -> float:
    """A lower bound [rad] on ``plan.undershoot_rad`` of every plan :func:`choose_settle_s` would
    accept (in its band to ``1e-6 |A|`` rad s) for a step of ``A = amplitude_rad`` from rest planned
    for ``settle_s``; 0 where there is none (no real zero outside the unit circle, a step too small
    to be a leg).

    Middleton's bound (docs/design.md section 9) on the LP's own samples: for a zero ``zeta`` of
    ``(Ad, Bd, C)`` and ``w = 1 / zeta``, every plan from rest that ends held (the planner pins the
    last state at the reference's equilibrium, and the aileron that holds it holds it on) has
    ``sum_k w^k y_k = C (I - w Ad)^-1 w Bd sum_k w^k u_k = 0``. Its samples ``1 .. K-1``, before
    ``K``, the first held to the band, are no further than ``U`` the wrong way; the later ones no
    further than ``b + v_k`` from the reference (``b``: the band, ``max(band |A|, band_floor_rad)``;
    ``sum v_k <= 1e-6 |A| / dt`` in an accepted plan, and the tail after the horizon holds the last
    sample), so

        U >= ((|A| - b) w^K - 1e-6 |A| / dt) / (w - w^K).

    The returned floor also takes off what the solver's tolerance may add up to in the sum (the
    dynamics', the output's, the band's and the first state's rows, and ``G(zeta)`` not quite 0 in
    floating point), and ``K tol`` (the wrong-way bound is a chain of rows). The roll between the
    samples is not bounded here; the LP does not see it either.
    """
    s = planner.settings
    a = abs(float(amplitude_rad))
    if a < s.min_leg_rad:  # a hold, not a leg: the LP counts no wrong way
        return 0.0
    zs = unstable_zeros(planner) if zeros is None else zeros
    if not zs:
        return 0.0
    enforce, _ = planner.band_mask(np.full(planner.nk, float(amplitude_rad)), 0.0, 0.0, settle_s)
    if not enforce.any():
        return 0.0
    k = int(np.argmax(enforce)) + 1  # enforce[i] is sample i + 1
    band = max(s.band * a, s.band_floor_rad)
    outside = 1e-6 * a / s.dt_s
    m = planner.ad.shape[0]
    floor = 0.0
    for z in zs:
        w = 1.0 / z
        ci = np.linalg.solve((np.eye(m) - w * planner.ad).T, planner.c)  # C (I - w Ad)^-1
        ci1 = float(np.sum(np.abs(ci)))
        g = w * float(ci @ planner.bd)  # G(zeta)
        slack = _LP_TOL * ((ci1 + 2.0) / (1.0 - w) + ci1) + abs(g) * s.aileron_limit_rad / (1.0 - w)
        held = (a - band) * w ** k - outside - (1.0 - w) * slack
        gap = w - w ** k
        if gap <= 0.0:  # every sample held to the band: no plan settles unless nothing is to be held
            bound = math.inf if held > 0.0 else 0.0
        else:
            bound = held / gap - k * _LP_TOL
        floor = max(floor, bound)
    return floor


def _passes(plan: Any, amplitude_rad: float, budget_rad: float) -> bool:
    """A plan of a step from rest that settles (inside its band to ``1e-6 |A|`` rad s) within the budget."""
    return bool(plan.ok and plan.meta["outside_band_rad_s"] <= 1e-6 * abs(amplitude_rad)
                and plan.undershoot_rad <= budget_rad)


def choose_settle_s(planner: Any, amplitude_rad: float, undershoot_budget: float,
                    *, skip: bool = False) -> tuple[float, Any]:
    """The shortest settling time of :data:`SETTLE_GRID_S` at which a step of ``amplitude_rad`` from rest
    settles (inside its band) with an undershoot of at most ``undershoot_budget`` of the step.

    A minimum-phase roll loop pays no undershoot: this is the fastest step the actuator allows (to
    the grid). A non-minimum-phase one trades undershoot for speed along its limit curve
    (docs/design.md section 9): the budget picks the point (8 %: about 12 s on thesis-roll).

    ``skip`` solves no LP where :func:`undershoot_floor` says no plan can pass (by
    :data:`SKIP_MARGIN`): the same settling time after fewer solves (on thesis-roll 3 of 20), but
    not the same plan bit for bit. Each solve starts from the last one's basis, so another path of
    solves ends at another optimum of the same LP, one the solver's tolerances cannot tell apart
    (on the cases of tests/test_plan_settle_search.py the aileron differs by up to 6e-5 rad, 3e-6
    on thesis-roll, and the undershoot by 1e-9 rad), and so do the flight's solves that start from it.
    """
    x0 = np.zeros(planner.m)
    ref = np.full(planner.nk, amplitude_rad)
    budget = undershoot_budget * abs(amplitude_rad)
    grid = [ts for ts in SETTLE_GRID_S if ts <= 0.8 * planner.settings.horizon_s]
    skipped: list[float] = []
    if skip:
        zeros = unstable_zeros(planner)
        for ts in grid if zeros else []:  # the floor falls as the settling time grows
            if SKIP_MARGIN * undershoot_floor(planner, amplitude_rad, ts, zeros) <= budget:
                break
            skipped.append(ts)
    best = None
    for ts in grid[len(skipped):]:
        plan = planner.solve(x0, ref, r_before=0.0, settle_s=ts)
        if not plan.ok:
            continue
        best = (ts, plan)
        if _passes(plan, amplitude_rad, budget):
            return ts, plan
    if best is None:
        # none passed, and none of the longer ones solved: the longest that does (as without skip)
        for ts in reversed(skipped):
            plan = planner.solve(x0, ref, r_before=0.0, settle_s=ts)
            if plan.ok:
                return ts, plan
        raise ValueError("no plan settles a step on this model within the horizon")
    return best


SIZE_BUCKET = 1.05
"""Leg sizes within this ratio of each other share one settling time (:class:`SettleTable`)."""


class SettleTable:
    """The settling time each leg is planned for, by the leg's size: a leg smaller than the first
    message's step (30 deg) gets :func:`choose_settle_s`'s for a step of its size from rest,
    searched once per size (sizes within :data:`SIZE_BUCKET` share it); a larger one the first
    step's (and :func:`_solve`'s re-solves at 1.25 x where it cannot settle by then).

    One settling time for every leg left a small step's authority unused: the right-half-plane
    file's 5 deg step settled in 3.8 s where its budget allows 2.5 s. A larger step is not searched:
    its own search's time (thesis-roll at 60 deg: 15 s for the budget's 8 %) flew at 1.37x the
    limit, the 30 deg step's 12 s at 1.22x (``make bench-plan``). The chosen time never falls as
    the step grows (a smaller step can fly the larger one's plan scaled down: its band is no
    narrower, its aileron within the same limits), so a size between two searched ones is searched
    only between their times, and one between two equal times is not searched at all.
    """

    def __init__(self, planner: Any, budget: float, amplitude_rad: float, settle_s: float) -> None:
        self.planner = planner
        self.budget = float(budget)
        self.zeros = unstable_zeros(planner)
        self.first = self._key(amplitude_rad)
        self.times: dict[int, float] = {self.first: float(settle_s)}
        grid = [ts for ts in SETTLE_GRID_S if ts <= 0.8 * planner.settings.horizon_s]
        self.grid = grid or [float(settle_s)]

    @staticmethod
    def _key(size_rad: float) -> int:
        return int(round(math.log(abs(size_rad)) / math.log(SIZE_BUCKET)))

    def settle_for(self, size_rad: float, default_s: float) -> float:
        """The settling time for a leg of ``size_rad`` (``default_s`` for a hold: no leg to settle)."""
        size = abs(float(size_rad))
        if not (math.isfinite(size) and size >= self.planner.settings.min_leg_rad):
            return default_s
        key = min(self._key(size), self.first)  # a larger step: the first one's
        if key in self.times:
            return self.times[key]
        lo = max((v for k, v in self.times.items() if k < key), default=0.0)
        hi = min((v for k, v in self.times.items() if k > key), default=math.inf)
        ts = hi if lo >= hi else self._search(size, lo, hi)
        self.times[key] = ts
        return ts

    def _search(self, size: float, lo: float, hi: float) -> float:
        """The shortest grid time in ``[lo, hi)`` at which a step of ``size`` from rest passes; ``hi``
        (which a larger step passed at) if none does."""
        p = self.planner
        budget = self.budget * size
        x0 = np.zeros(p.m)
        ref = np.full(p.nk, size)
        cands = [ts for ts in self.grid if lo <= ts < hi]
        for ts in cands:
            if self.zeros and SKIP_MARGIN * undershoot_floor(p, size, ts, self.zeros) > budget:
                continue
            if _passes(p.solve(x0, ref, r_before=0.0, settle_s=ts), size, budget):
                return ts
        return hi


def _leg_size(planner: Any, req: dict[str, Any]) -> float:
    """The size of the leg a request's plan starts in [rad] (as :meth:`RollPlanner.legs` counts it)."""
    leg = planner.legs(np.asarray(req["ref"], float), float(req["r_before"]), float(req["since"]),
                       float(req["settle"]))[0]
    return abs(float(leg["b"]) - float(leg["a"]))


def _solve(planner: Any, req: dict[str, Any], table: SettleTable | None = None) -> dict[str, Any]:
    settle = float(req["settle"])
    if table is not None:
        settle = table.settle_for(_leg_size(planner, req), settle)
    tries = 0
    total_s = 0.0
    while True:
        plan = planner.solve(req["x0"], req["ref"], u_prev=req["u_prev"], y_off=req["y_off"], gain=req["gain"],
                             y_now=req["y_now"], r_before=req["r_before"], since_change_s=req["since"],
                             settle_s=settle)
        total_s += plan.solve_s
        tries += 1
        leg = max(abs(float(req["ref"][-1]) - float(req["r_before"])), math.radians(1.0))
        if not plan.ok or plan.meta["outside_band_rad_s"] <= 1e-6 * leg or tries >= 4:
            break
        settle *= 1.25
    return {"id": req["id"], "status": plan.status, "u": plan.u.tolist(), "y": plan.y.tolist(),
            "solve_s": total_s, "iterations": plan.iterations, "tries": tries, "settle": settle,
            "undershoot": plan.undershoot_rad, "overshoot": plan.overshoot_rad}


def _start(fin: IO[bytes], fout: IO[bytes]) -> SettleTable | int:
    """The planner the first message asks for (in its settling times' table), its answer written; or
    the exit code if none."""
    from companion.planner import PlannerSettings, RollPlanner

    init = read_msg(fin)
    if init is None:
        return 1
    try:
        settings = PlannerSettings(**init["settings"])
        planner = RollPlanner(init["num"], init["den"], settings, sampled=init.get("sampled"))
        # skip: the same settling time after a few solves instead of twenty on thesis-roll (0.3 of the
        # worker's 0.85 CPU s), its plan equal to the full search's within the LP's tolerances
        amp = float(init["amplitude"])
        settle, unit = choose_settle_s(planner, amp, init["budget"], skip=True)
        table = SettleTable(planner, init["budget"], amp, settle)
        first = float(init.get("first", amp))
        if table._key(first) < table.first:
            # the step expected is smaller: the shape its first ticks fly is its own plan's
            first_s = table.settle_for(first, settle)
            unit = planner.solve(np.zeros(planner.m), np.full(planner.nk, first), r_before=0.0, settle_s=first_s)
            if not unit.ok:
                raise ValueError(f"no plan of a {math.degrees(first):g} deg step: {unit.status}")
            amp = first
        write_msg(fout, {"ok": True, "settle": settle, "unit_u": (unit.u / amp).tolist(),
                         "unit_y": (unit.y / amp).tolist(), "m": planner.m})
    except Exception as exc:  # reported to the flight process, which refuses to build
        write_msg(fout, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})
        return 2
    return table


def main(argv: list[str] | None = None) -> int:
    # start-up (its modules, the planner's rows, the first solves) left some 76k tracked objects and
    # about 700 unreachable ones when the worker was exec'd and imported scipy: the collector's passes
    # over them cost 30-50 ms of its ~0.85 CPU s then. It runs again once the first answer is out, on
    # what the requests allocate (what start-up left is frozen: never walked again; a forked worker
    # has frozen the flight process's objects before this)
    leave_pinned_cpu()  # it solves ahead while the flight flies on: not on the lockstep pair's one CPU
    fin, fout = sys.stdin.buffer, sys.stdout.buffer
    gc.disable()
    try:
        table = _start(fin, fout)
    finally:
        gc.freeze()
        gc.enable()
    if isinstance(table, int):
        return table
    while True:
        req = read_msg(fin)
        if req is None:
            return 0
        try:
            write_msg(fout, _solve(table.planner, req, table))
        except Exception as exc:  # one bad request: the flight keeps its plan
            write_msg(fout, {"id": req.get("id", -1), "status": f"error: {type(exc).__name__}: {exc}"})


if __name__ == "__main__":
    raise SystemExit(main())
