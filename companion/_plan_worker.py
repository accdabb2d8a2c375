"""The planner's solver process: ``python -m companion._plan_worker``, one per flight, spoken to over its pipes.

The flight process never imports the LP solver (HiGHS holds the GIL while it solves, and it and
its model cost memory): it writes a request to this process's stdin and reads the plan from its
stdout when it is there, flying the previous plan and its feedback in the meantime
(:mod:`companion.plan_control`). Messages are :mod:`marshal` dicts of plain floats, lists and
strings, each after a 4-byte little-endian length.

The first message builds the planner (``num``, ``den``, ``settings``) and chooses the settling
time every leg is planned for (:func:`choose_settle_s`, which solves no LP at a settling time
Middleton's bound rules out); the answer carries it and the plan of a
unit step from rest (the shape the flight flies for the first ticks after a reference jump, while
the solve for the jump runs). Then each request is one :meth:`RollPlanner.solve`; a plan that
cannot settle by the asked time is solved again with 1.25 x the time (at most four times).
"""

from __future__ import annotations

import gc
import marshal
import math
import struct
import sys
from typing import IO, Any

import numpy as np

__all__ = ["read_msg", "write_msg", "choose_settle_s", "undershoot_floor", "unstable_zeros", "main"]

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
        if plan.meta["outside_band_rad_s"] <= 1e-6 * abs(amplitude_rad) and plan.undershoot_rad <= budget:
            return ts, plan
    if best is None:
        # none passed, and none of the longer ones solved: the longest that does (as without skip)
        for ts in reversed(skipped):
            plan = planner.solve(x0, ref, r_before=0.0, settle_s=ts)
            if plan.ok:
                return ts, plan
        raise ValueError("no plan settles a step on this model within the horizon")
    return best


def _solve(planner: Any, req: dict[str, Any]) -> dict[str, Any]:
    settle = float(req["settle"])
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


def _start(fin: IO[bytes], fout: IO[bytes]) -> Any:
    """The planner the first message asks for, its answer written; or the exit code (an int) if none."""
    from companion.planner import PlannerSettings, RollPlanner

    init = read_msg(fin)
    if init is None:
        return 1
    try:
        settings = PlannerSettings(**init["settings"])
        planner = RollPlanner(init["num"], init["den"], settings, sampled=init.get("sampled"))
        # skip: the same settling time after a few solves instead of twenty on thesis-roll (0.3 of the
        # worker's 0.85 CPU s), its plan equal to the full search's within the LP's tolerances
        settle, unit = choose_settle_s(planner, init["amplitude"], init["budget"], skip=True)
        write_msg(fout, {"ok": True, "settle": settle, "unit_u": (unit.u / init["amplitude"]).tolist(),
                         "unit_y": (unit.y / init["amplitude"]).tolist(), "m": planner.m})
    except Exception as exc:  # reported to the flight process, which refuses to build
        write_msg(fout, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})
        return 2
    return planner


def main(argv: list[str] | None = None) -> int:
    # start-up (scipy's and highspy's modules, the planner's rows, the first solves) leaves some 76k
    # tracked objects and about 700 unreachable ones: the collector's passes over them cost 30-50 ms
    # of the worker's ~0.85 CPU s. It runs again once the first answer is out, on what the requests
    # allocate (what start-up left is frozen: never walked again)
    fin, fout = sys.stdin.buffer, sys.stdout.buffer
    gc.disable()
    try:
        planner = _start(fin, fout)
    finally:
        gc.freeze()
        gc.enable()
    if isinstance(planner, int):
        return planner
    while True:
        req = read_msg(fin)
        if req is None:
            return 0
        try:
            write_msg(fout, _solve(planner, req))
        except Exception as exc:  # one bad request: the flight keeps its plan
            write_msg(fout, {"id": req.get("id", -1), "status": f"error: {type(exc).__name__}: {exc}"})


if __name__ == "__main__":
    raise SystemExit(main())
