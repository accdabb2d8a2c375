"""``python -m tools bench-plan``: the ``plan`` controller measured on the wire, leg by leg, and its solver timed.

Each case is one lockstep flight (plantsim and the companion over loopback UDP, the MCAP read back);
every reference change of the flight is judged as its own leg from the TRUE roll (ATTITUDE):

- settling: the time after the change from which the roll stays within 2 % of the leg's size of
  the new reference (up to the next change);
- undershoot: how far the roll went the wrong way from where the leg started (from the preview's
  start when the controller looked ahead), overshoot: past the new reference, both in % of the leg;
- for a step from rest on a non-minimum-phase model: "x the limit", the undershoot over the least
  any controller can reach at that settling time for that step (the LP of
  ``tools.design.causal_limit``, with the flight's preview); on a minimum-phase model: the
  settling time over the actuator-limited minimum time (the shortest settling time at which that
  LP is feasible, by bisection);
- whether protection released.

Then the solver alone (the LP of ``companion.planner`` in this process, warm as in flight) over a
sweep of requests: solve time p50/p99, beside the plan delay and the tick budget at 50 and 250 Hz,
and realtime flights at 50 and 250 Hz for late plans, tick cost and the flight process's peak memory.

Lockstep flights are deterministic; the realtime figures depend on the machine's load. This is a
benchmark (minutes), not a test: ``make bench-plan``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Case", "CASES", "legs", "main"]

NMP_FILE = """name = "nmp-file"
description = "a right-half-plane zero at 4 rad/s and an integrator"
[transfer_function]
num = [-0.5, 2.0]
den = [1.0, 3.0, 2.0, 0.0]
"""
MP_FILE = """name = "mp-file"
description = "minimum phase, an integrator"
[transfer_function]
num = [20.0]
den = [1.0, 8.0, 0.0]
"""


@dataclass(frozen=True)
class Case:
    name: str
    group: str
    companion: tuple[str, ...] = ()
    plant: tuple[str, ...] = ()
    plan: str | None = None  # CSV rows after the header
    duration_s: float = 40.0
    model: str = "thesis-roll"
    preview_s: float = 0.0
    clock: str = "lockstep"
    rate_hz: float = 50.0


def _plan(rows: Sequence[tuple[float, float]]) -> str:
    return "\n".join(f"{t:g},{r:g}" for t, r in rows)


def _cases(quick: bool) -> list[Case]:
    out: list[Case] = []
    for a in ((5, 30, 60) if quick else (5, 10, 20, 30, 45, 60)):
        extra = ("--bank-limit", "60", "--max-bank", "75") if a > 45 else ()
        out.append(Case(f"step {a} deg", "steps", ("--amplitude", str(a), *extra)))
    plans: dict[str, list[tuple[float, float]]] = {
        "staircase 15, 30 deg 5 s apart": [(0, 0), (1, 0), (1, 15), (6, 15), (6, 30)],
        "reversal +30, -30 deg": [(0, 0), (1, 0), (1, 30), (16, 30), (16, -30)],
        "staircase 10, 20, 30, 0 deg 3 s apart": [(0, 0), (1, 0), (1, 10), (4, 10), (4, 20), (7, 20), (7, 30),
                                                  (20, 30), (20, 0)],
        "ramp 0 -> 30 deg in 10 s, back in 10 s": [(0, 0), (1, 0), (11, 30), (25, 30), (35, 0)],
    }
    previews = (0, 10) if quick else (0, 5, 10, 30)
    for pv in previews:
        for name, rows in plans.items():
            # with preview the plan starts later so the controller can look ahead into it
            shift = float(pv)
            rows_s = [(0.0, 0.0)] + [(t + shift, r) for t, r in rows[1:]]
            out.append(Case(f"{name}, preview {pv} s", "plans", plan=_plan(rows_s), preview_s=float(pv),
                            duration_s=45.0 + shift))
    for g in ((0.8, 1.2) if quick else (0.8, 0.9, 1.1, 1.2)):
        for a in ((30,) if quick else (5, 30, 45)):
            out.append(Case(f"gain x{g:g}, step {a} deg", "gain", ("--amplitude", str(a)), ("--gain-scale", f"{g:g}")))
    for a in ((30,) if quick else (5, 30)):
        out.append(Case(f"f16-lateral step {a} deg", "models", ("--amplitude", str(a)), model="f16-lateral",
                        duration_s=20.0))
        out.append(Case(f"mp file 20/(s(s+8)) step {a} deg", "models", ("--amplitude", str(a)), model="@mp",
                        duration_s=20.0))
        out.append(Case(f"nmp file (-0.5s+2)/(s(s+1)(s+2)) step {a} deg", "models", ("--amplitude", str(a)),
                        model="@nmp", duration_s=30.0))
    out.append(Case("disturbance 4.6, step 30 deg", "disturbance", plant=("--disturbance",)))
    out.append(Case("disturbance 4.6, step 30 deg, ff-2dof", "disturbance", ("--controller", "ff-2dof"),
                    ("--disturbance",)))
    for hz in (50.0, 250.0):
        out.append(Case(f"realtime {hz:g} Hz, staircase", "realtime",
                        plan=_plan([(float(t), float(r)) for t, r in plans["staircase 15, 30 deg 5 s apart"]]),
                        clock="realtime", rate_hz=hz, duration_s=20.0))
    return out


CASES = _cases(False)


def legs(t: np.ndarray, r: np.ndarray, y: np.ndarray, preview_s: float = 0.0) -> list[dict[str, float]]:
    """Every reference step of a flight as its own leg (ramps: one leg from the ramp's start to its end).

    ``t`` [s], ``r`` and ``y`` [rad] per tick. Each leg: ``t0`` (the change), ``from``/``to`` [deg],
    ``settling_s`` (NaN if it never settled before the next change), ``undershoot_pct``,
    ``overshoot_pct``, ``from_rest`` (the roll was settled on ``from`` when the leg began), ``ramp``.
    """
    dr = np.diff(r)
    moving = np.abs(dr) > math.radians(1e-3)
    out: list[dict[str, float]] = []
    i = 0
    n = r.size
    changes: list[tuple[int, int]] = []  # (first tick of the new value, index where the change began)
    while i < n - 1:
        if moving[i]:
            j = i
            while j < n - 1 and moving[j]:
                j += 1
            changes.append((j, i))
            i = j
        else:
            i += 1
    for c, (k_end, k_start) in enumerate(changes):
        k_next = changes[c + 1][1] if c + 1 < len(changes) else n
        r0, r1 = float(r[k_start]), float(r[k_end])
        size = r1 - r0
        if abs(size) < math.radians(0.5):
            continue
        sgn = 1.0 if size > 0 else -1.0
        band = 0.02 * abs(size)
        seg = slice(k_end, k_next)
        ts, ys = t[seg], y[seg]
        outside = np.nonzero(np.abs(ys - r1) > band)[0]
        if outside.size == 0:
            settle = 0.0
        elif outside[-1] + 1 < ys.size and ts[-1] - ts[outside[-1]] >= 2.0:
            settle = float(ts[outside[-1] + 1] - t[k_start])
        else:
            settle = math.nan
        k_pre = int(np.searchsorted(t, t[k_start] - preview_s)) if preview_s > 0 else k_start
        if c > 0:  # not before the previous leg settled (its own motion is not this leg's wrong way)
            prev = out[-1] if out else None
            settled_at = (prev["t0"] + prev["settling_s"]) if prev and math.isfinite(prev["settling_s"]) else t[k_start]
            k_pre = max(k_pre, int(np.searchsorted(t, settled_at)), changes[c - 1][0])
            k_pre = min(k_pre, k_start)
        ypre = y[k_pre:k_next]
        y0 = float(y[k_pre])  # the wrong way is counted from where the roll was when the leg began
        under = max(0.0, float(np.max(-(ypre - y0) * sgn))) / abs(size) * 100
        over = max(0.0, float(np.max((ys - r1) * sgn))) / abs(size) * 100
        before = y[max(0, k_pre - 25):k_pre + 1]
        from_rest = bool(np.all(np.abs(before - r0) <= max(0.02 * abs(size), math.radians(0.2))))
        out.append({"t0": float(t[k_start]), "from": math.degrees(r0), "to": math.degrees(r1),
                    "settling_s": settle, "undershoot_pct": under, "overshoot_pct": over,
                    "from_rest": float(from_rest), "ramp": float(k_end - k_start > 1)})
    return out


def _limit(num: Any, den: Any, amp_deg: float, ts: float, preview_s: float) -> float:
    from tools.design.causal_limit import LimitProblem, solve_limit

    if not (math.isfinite(ts) and ts > 0.2):
        return math.nan
    sol = solve_limit(LimitProblem(num=tuple(num), den=tuple(den), amplitude_deg=abs(amp_deg), preview_s=preview_s,
                                   horizon_s=max(40.0, ts + 20.0)), round(ts, 2))
    return sol.undershoot_pct if sol.status == "optimal" else math.nan


def _least_time(num: Any, den: Any, amp_deg: float, undershoot_pct: float, preview_s: float, ts_max: float) -> float:
    """The shortest 2 % settling time [s] at which the limit LP's undershoot is no more than
    ``undershoot_pct`` (:func:`tools.design.causal_limit.least_settling_time`, to 0.02 s, from the
    flown time): where the limit curve is steep, the distance to it along the time axis (a
    right-half-plane zero at 4 rad/s: 7.5x less undershoot for 0.5 s more, so 0.04 s of a measured
    settling time is 1.15x)."""
    from tools.design.causal_limit import least_settling_time

    if not (math.isfinite(undershoot_pct) and math.isfinite(ts_max) and ts_max > 0.2):
        return math.nan
    return least_settling_time(lambda ts: _limit(num, den, amp_deg, ts, preview_s), undershoot_pct,
                               hint_s=ts_max, resolution=0.0)


def _min_time(num: Any, den: Any, amp_deg: float) -> float:
    """The shortest 2 % settling time the actuator allows a step (LP feasibility, bisection to 0.05 s)."""
    from tools.design.causal_limit import LimitProblem, solve_limit

    p = LimitProblem(num=tuple(num), den=tuple(den), amplitude_deg=abs(amp_deg), horizon_s=20.0, dt_s=0.05)
    lo, hi = 0.05, 10.0
    if solve_limit(p, hi).status != "optimal":
        return math.nan
    while hi - lo > 0.05:
        mid = 0.5 * (lo + hi)
        if solve_limit(p, mid).status == "optimal":
            hi = mid
        else:
            lo = mid
    return hi


@dataclass
class Flown:
    case: Case
    rc: int
    summary: dict[str, Any]
    legs: list[dict[str, float]] = field(default_factory=list)
    peak_rss_mb: float = math.nan
    solve_ms: list[float] = field(default_factory=list)
    late: int = 0


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def fly(case: Case, workdir: Path) -> Flown:
    from tools.logs.columns import read_flight
    from tools.logs.metrics import control_arrays
    from tools.sitl import free_udp_port, wait_udp_bound

    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    d = Path(tempfile.mkdtemp(dir=workdir))
    model = case.model
    if model.startswith("@"):
        mf = d / f"{model[1:]}.toml"
        mf.write_text(NMP_FILE if model == "@nmp" else MP_FILE)
        model = str(mf)
    port = free_udp_port()
    rec = d / "flight.mcap"
    comp = [sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}", "--clock", case.clock,
            "--rate", f"{case.rate_hz:g}", "--model", model, "--duration", f"{case.duration_s:g}", "--record", str(rec),
            "--json", "--quiet", "--connect-timeout", "30",
            *(() if "--controller" in case.companion else ("--controller", "plan")), *case.companion]
    if case.plan is not None:
        pf = d / "plan.csv"
        pf.write_text("time_s,roll_deg\n" + case.plan + "\n")
        comp += ["--reference-file", str(pf), "--preview", f"{case.preview_s:g}"]
    plant = [sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}", "--clock", case.clock,
             "--period", f"{1.0 / case.rate_hz:g}", "--model", model, "--seed", "0", "--quiet", *case.plant]
    cp = subprocess.Popen(comp, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    wait_udp_bound(port, 30.0, alive=lambda: cp.poll() is None)
    pp = subprocess.Popen(plant, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    peak = math.nan
    try:
        t_end = time.monotonic() + 600
        while cp.poll() is None and time.monotonic() < t_end:
            v = _rss_mb(cp.pid)
            peak = v if not math.isfinite(peak) else max(peak, v if math.isfinite(v) else peak)
            time.sleep(0.1)
        out, err = cp.communicate(timeout=60)
    finally:
        if cp.poll() is None:
            cp.kill()
        pp.terminate()
        try:
            pp.wait(10)
        except subprocess.TimeoutExpired:
            pp.kill()
    try:
        summary = json.loads(out)
    except json.JSONDecodeError:
        summary = {"reason": f"no summary: {err[-500:]}"}
    flown = Flown(case, cp.returncode, summary, peak_rss_mb=peak)
    if rec.exists():
        c = control_arrays(read_flight(str(rec)))
        if c:
            t = np.asarray(c["t_s"], float)
            r = np.asarray(c["reference_rad"], float)
            y = np.asarray(c["roll_rad"], float)
            flown.legs = legs(t, r, y, case.preview_s)
            sm = c.get("terms.solve_ms")
            pid = c.get("terms.plan_id")
            if sm is not None and pid is not None:
                sm, pid = np.asarray(sm, float), np.asarray(pid, float)
                first = np.nonzero(np.diff(pid, prepend=np.nan) != 0)[0]
                flown.solve_ms = [float(v) for v in sm[first] if math.isfinite(v)]
            late = c.get("terms.late_plans")
            if late is not None and len(late):
                flown.late = int(np.nanmax(np.asarray(late, float)))
    return flown


def _model_polys(case: Case) -> tuple[Any, Any]:
    from companion.design.models import roll_model

    if case.model == "@nmp":
        return (-0.5, 2.0), (1.0, 3.0, 2.0, 0.0)
    if case.model == "@mp":
        return (20.0,), (1.0, 8.0, 0.0)
    m = roll_model(case.model)
    return m.num, m.den


def solver_sweep(n: int = 40) -> dict[str, float]:
    """The LP alone, warm as in flight: steps of 5-60 deg from rest and re-plans mid-manoeuvre."""
    from companion.design.models import THESIS_ROLL_DEN, THESIS_ROLL_NUM
    from companion.planner import PlannerSettings, RollPlanner

    p = RollPlanner(THESIS_ROLL_NUM, THESIS_ROLL_DEN, PlannerSettings(horizon_s=25.0))
    rng = np.random.default_rng(1)
    times = []
    x = np.zeros(p.m)
    for _ in range(n):
        amp = math.radians(float(rng.uniform(5, 60)) * (1 if rng.random() < 0.7 else -1))
        plan = p.solve(x, np.full(p.nk, amp), r_before=0.0, settle_s=12.0, gain=float(rng.uniform(0.8, 1.2)))
        times.append(plan.solve_s * 1e3)
        if plan.ok and rng.random() < 0.5:  # the next one mid-manoeuvre, from the plan's state 2 s in
            x = plan.x[min(20, plan.x.shape[0] - 1)]
        else:
            x = np.zeros(p.m)
    t = np.asarray(times)
    return {"n": float(t.size), "p50_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
            "max_ms": float(t.max())}


def _fmt(v: float, f: str = "{:.2f}") -> str:
    return "-" if not (isinstance(v, float | int) and math.isfinite(v)) else f.format(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools bench-plan", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer cases (about a quarter)")
    ap.add_argument("--group", action="append", default=None,
                    choices=["steps", "plans", "gain", "models", "disturbance", "realtime", "solver"],
                    help="only these groups (repeatable; default all)")
    ap.add_argument("--json", metavar="PATH", default=None, help="also write every figure as JSON")
    args = ap.parse_args(argv)
    groups = set(args.group or ["steps", "plans", "gain", "models", "disturbance", "realtime", "solver"])
    cases = [c for c in _cases(args.quick) if c.group in groups]
    report: dict[str, Any] = {"cases": []}
    lp_cache: dict[tuple[Any, ...], float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-plan-") as tmp:
        for i, case in enumerate(cases, 1):
            t0 = time.monotonic()
            f = fly(case, Path(tmp))
            num, den = _model_polys(case)
            from tools.design.causal_limit import has_rhp_zero

            nmp = has_rhp_zero(num)
            trips = int((f.summary.get("pilot") or {}).get("protection_trips", -1))
            print(f"[{i}/{len(cases)}] {case.name}: exit {f.rc}, releases {trips}, "
                  f"{time.monotonic() - t0:.0f} s wall", file=sys.stderr, flush=True)
            rows = []
            for leg in f.legs:
                amp = leg["to"] - leg["from"]
                ratio = ratio_time = math.nan
                what = ""
                # every settled leg against the single-step optimum for its size (and the case's
                # preview): from rest that is its own limit; a leg that began while the roll still
                # moved is compared with the same optimum, as the issue's "each leg within 1.5x of the
                # single-step optimum for its size" asks (a leg cut short by the next change has no
                # settling time to judge it at)
                if not leg["ramp"] and math.isfinite(leg["settling_s"]):
                    if nmp:
                        key = ("lim", case.model, round(abs(amp), 2), round(leg["settling_s"], 1), case.preview_s)
                        if key not in lp_cache:
                            lp_cache[key] = _limit(num, den, amp, round(leg["settling_s"], 1), case.preview_s)
                        lim = lp_cache[key]
                        ratio = leg["undershoot_pct"] / lim if lim > 0 else math.nan
                        what = f"limit {_fmt(lim, '{:.3g}')} %"
                        if case.model.startswith("@"):  # a model file: its limit also along the time axis
                            tkey = ("time", case.model, round(abs(amp), 2), round(leg["undershoot_pct"], 4), case.preview_s)
                            if tkey not in lp_cache:
                                lp_cache[tkey] = _least_time(num, den, amp, leg["undershoot_pct"], case.preview_s,
                                                             round(leg["settling_s"], 2))
                            t_least = lp_cache[tkey]
                            ratio_time = leg["settling_s"] / t_least if t_least > 0 else math.nan
                            what += f"; in time {_fmt(ratio_time)} x: that undershoot at {_fmt(t_least)} s"
                        what += "" if leg["from_rest"] else ", single step; not from rest"
                    else:
                        key = ("min", case.model, round(abs(amp), 2), 0.0, 0.0)
                        if key not in lp_cache:
                            lp_cache[key] = _min_time(num, den, amp)
                        tmin = lp_cache[key]
                        ratio = leg["settling_s"] / tmin if tmin > 0 else math.nan
                        what = f"min time {_fmt(tmin)} s" + ("" if leg["from_rest"] else ", single step; not from rest")
                rows.append({**leg, "ratio": ratio, "ratio_time": ratio_time, "against": what})
                print(f"    leg {leg['from']:+.0f} -> {leg['to']:+.0f} deg at {leg['t0']:.1f} s: settles "
                      f"{_fmt(leg['settling_s'])} s, undershoot {_fmt(leg['undershoot_pct'])} %, overshoot "
                      f"{_fmt(leg['overshoot_pct'])} %" + (f", {ratio:.2f} x ({what})" if math.isfinite(ratio) else ""))
            if f.solve_ms:
                sm = np.asarray(f.solve_ms)
                print(f"    plans {sm.size}, solve p50 {np.median(sm):.1f} ms p99 {np.percentile(sm, 99):.1f} ms, "
                      f"late {f.late}; flight process peak {f.peak_rss_mb:.1f} MB")
            timing = f.summary.get("timing") or {}
            tc = timing.get("tick_cost") or {}
            if case.clock == "realtime":
                print(f"    tick cost p50 {_fmt(tc.get('p50_us', math.nan), '{:.0f}')} us p99 "
                      f"{_fmt(tc.get('p99_us', math.nan), '{:.0f}')} us of {1e6 / case.rate_hz:.0f} us; missed "
                      f"deadlines {timing.get('missed_deadlines')}")
            report["cases"].append({"name": case.name, "group": case.group, "exit": f.rc, "releases": trips,
                                    "legs": rows, "solve_ms": f.solve_ms, "late_plans": f.late,
                                    "peak_rss_mb": f.peak_rss_mb, "tick_cost": tc,
                                    "missed_deadlines": timing.get("missed_deadlines")})
    if "solver" in groups:
        sw = solver_sweep()
        report["solver"] = sw
        from companion.plan_control import PlanParams

        delay_ms = 1e3 * PlanParams().plan_delay_s
        print(f"solver alone (thesis-roll, 250 samples of 0.1 s, warm): p50 {sw['p50_ms']:.1f} ms, "
              f"p99 {sw['p99_ms']:.1f} ms, max {sw['max_ms']:.1f} ms over {sw['n']:.0f} solves; the plan delay "
              f"is {delay_ms:.0f} ms ({delay_ms / 20:.0f} ticks at 50 Hz, {delay_ms / 4:.0f} at 250 Hz): a solve "
              f"runs in its own process and never takes a tick's time (a late one: the plan in force flies on)")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
