"""The planner's solver process: ``python -m companion._plan_worker``, one per flight, spoken to over its pipes.

The flight process never imports the LP solver (HiGHS holds the GIL while it solves, and it and
its model cost memory): it writes a request to this process's stdin and reads the plan from its
stdout when it is there, flying the previous plan and its feedback in the meantime
(:mod:`companion.plan_control`). Messages are :mod:`marshal` dicts of plain floats, lists and
strings, each after a 4-byte little-endian length.

The first message builds the planner (``num``, ``den``, ``settings``) and chooses the settling
time every leg is planned for (:func:`choose_settle_s`); the answer carries it and the plan of a
unit step from rest (the shape the flight flies for the first ticks after a reference jump, while
the solve for the jump runs). Then each request is one :meth:`RollPlanner.solve`; a plan that
cannot settle by the asked time is solved again with 1.25 x the time (at most four times).
"""

from __future__ import annotations

import marshal
import math
import struct
import sys
from typing import IO, Any

import numpy as np

__all__ = ["read_msg", "write_msg", "choose_settle_s", "main"]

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


def choose_settle_s(planner: Any, amplitude_rad: float, undershoot_budget: float) -> tuple[float, Any]:
    """The shortest settling time of :data:`SETTLE_GRID_S` at which a step of ``amplitude_rad`` from rest
    settles (inside its band) with an undershoot of at most ``undershoot_budget`` of the step.

    A minimum-phase roll loop pays no undershoot: this is the fastest step the actuator allows (to
    the grid). A non-minimum-phase one trades undershoot for speed along its limit curve
    (docs/design.md section 9): the budget picks the point (8 %: about 12 s on thesis-roll).
    """
    x0 = np.zeros(planner.m)
    ref = np.full(planner.nk, amplitude_rad)
    best = None
    for ts in SETTLE_GRID_S:
        if ts > 0.8 * planner.settings.horizon_s:
            break
        plan = planner.solve(x0, ref, r_before=0.0, settle_s=ts)
        if not plan.ok:
            continue
        best = (ts, plan)
        if plan.meta["outside_band_rad_s"] <= 1e-6 * abs(amplitude_rad) and \
                plan.undershoot_rad <= undershoot_budget * abs(amplitude_rad):
            return ts, plan
    if best is None:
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


def main(argv: list[str] | None = None) -> int:
    from companion.planner import PlannerSettings, RollPlanner

    fin, fout = sys.stdin.buffer, sys.stdout.buffer
    init = read_msg(fin)
    if init is None:
        return 1
    try:
        settings = PlannerSettings(**init["settings"])
        planner = RollPlanner(init["num"], init["den"], settings)
        settle, unit = choose_settle_s(planner, init["amplitude"], init["budget"])
        write_msg(fout, {"ok": True, "settle": settle, "unit_u": (unit.u / init["amplitude"]).tolist(),
                         "unit_y": (unit.y / init["amplitude"]).tolist(), "m": planner.m})
    except Exception as exc:  # reported to the flight process, which refuses to build
        write_msg(fout, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})
        return 2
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
