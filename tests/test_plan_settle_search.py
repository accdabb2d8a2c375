"""The plan worker's settling-time search (``companion._plan_worker.choose_settle_s``) with and without
``skip``: the LPs that :func:`undershoot_floor` proves cannot pass, left unsolved.

Oracles: the search as it was (a copy of its loop, here), which solves every grid point; on the
models the ``plan`` controller flies (thesis-roll, its gain x0.8 and x1.2, f16-lateral, the two
model files of ``make bench-plan``), each as the flight process's first message to the worker
builds its planner. ``skip=False`` is that search bit for bit. ``skip=True`` picks the same settling
time after fewer solves, and a plan the solver cannot tell from the old one (the same undershoot,
band and objective to its tolerances); its aileron is not the same to the bit (each solve starts
from the last one's basis, so a shorter path of solves ends at another vertex of a flat optimum).
The floor itself: below every plan's undershoot that the old search solved, and within 0.1 % of
the LP's on an actuator without limits (so it is not loose by a factor that would hide an error).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from lp_tolerance import HIGHS_FEASIBILITY_TOL

from companion._plan_worker import (
    SETTLE_GRID_S,
    SettleTable,
    _solve,
    choose_settle_s,
    undershoot_floor,
    unstable_zeros,
)
from companion.design.models import roll_model
from companion.plan_control import PREVIEW_SETTLE_S, PlanParams
from companion.planner import PlannerSettings, RollPlanner
from protocol.modelfile import parse_model_text

NMP_FILE = """name = "nmp-file"
[transfer_function]
num = [-0.5, 2.0]
den = [1.0, 3.0, 2.0, 0.0]
"""
MP_FILE = """name = "mp-file"
[transfer_function]
num = [20.0]
den = [1.0, 8.0, 0.0]
"""
BUDGET = PlanParams().undershoot_budget


def _model(name: str) -> tuple[list[float], list[float]]:
    if name.startswith("thesis-roll x"):
        m = roll_model("thesis-roll")
        k = float(name.rsplit("x", 1)[1])
        return [k * v for v in m.num], list(m.den)
    if name in ("nmp-file", "mp-file"):
        num, den = parse_model_text(NMP_FILE if name == "nmp-file" else MP_FILE).roll_tf()
        return list(num), list(den)
    m = roll_model(name)
    return list(m.num), list(m.den)


def _planner(name: str) -> RollPlanner:
    """The planner as the worker builds it from the flight process's first message (50 Hz, the
    shipped actuator and bank limits, PlanParams' horizon)."""
    num, den = _model(name)
    p = PlanParams()
    settings = PlannerSettings(dt_s=5 * 0.02, horizon_s=max(p.horizon_s, p.preview_s + PREVIEW_SETTLE_S),
                               aileron_limit_rad=math.radians(21.5), bank_limit_rad=math.radians(75.0))
    s_dict = {k: float(getattr(settings, k)) for k in settings.__dataclass_fields__}
    return RollPlanner([float(v) for v in num], [float(v) for v in den], PlannerSettings(**s_dict))


def _old_search(planner: RollPlanner, amplitude_rad: float, undershoot_budget: float
                ) -> tuple[float, Any, list[tuple[float, Any]]]:
    """choose_settle_s's loop before ``skip`` (and every plan it solved, shortest first)."""
    x0 = np.zeros(planner.m)
    ref = np.full(planner.nk, amplitude_rad)
    best = None
    seen: list[tuple[float, Any]] = []
    for ts in SETTLE_GRID_S:
        if ts > 0.8 * planner.settings.horizon_s:
            break
        plan = planner.solve(x0, ref, r_before=0.0, settle_s=ts)
        seen.append((ts, plan))
        if not plan.ok:
            continue
        best = (ts, plan)
        if plan.meta["outside_band_rad_s"] <= 1e-6 * abs(amplitude_rad) and \
                plan.undershoot_rad <= undershoot_budget * abs(amplitude_rad):
            return ts, plan, seen
    assert best is not None
    return best[0], best[1], seen


def _same_bits(a: Any, b: Any) -> bool:
    return (np.array_equal(a.u, b.u) and np.array_equal(a.y, b.y) and np.array_equal(a.x, b.x)
            and a.status == b.status and a.undershoot_rad == b.undershoot_rad
            and a.overshoot_rad == b.overshoot_rad and a.meta == b.meta)


CASES = [
    ("thesis-roll", 30.0), ("thesis-roll", 5.0), ("thesis-roll", 60.0), ("thesis-roll x0.8", 30.0),
    ("thesis-roll x1.2", 45.0), ("f16-lateral", 30.0), ("nmp-file", 30.0), ("nmp-file", 60.0),
    ("mp-file", 30.0),
]


@pytest.mark.parametrize(("model", "deg"), CASES, ids=[f"{m} {d:g} deg" for m, d in CASES])
def test_skip_picks_the_same_settling_time_after_fewer_solves(model: str, deg: float) -> None:
    amp = math.radians(deg)
    old = _planner(model)
    ts0, plan0, seen = _old_search(old, amp, BUDGET)
    obj0 = old._h.getInfo().objective_function_value

    same = _planner(model)
    ts1, plan1 = choose_settle_s(same, amp, BUDGET, skip=False)
    assert ts1 == ts0 and _same_bits(plan1, plan0) and same.solves == old.solves

    new = _planner(model)
    ts2, plan2 = choose_settle_s(new, amp, BUDGET, skip=True)
    obj2 = new._h.getInfo().objective_function_value
    print(f"\n{model} {deg:g} deg: settle {ts0:g} s; LPs {old.solves} without skip, {new.solves} with "
          f"(aileron differs by {np.max(np.abs(plan2.u - plan0.u)):.1e} rad)")
    assert ts2 == ts0
    assert plan2.ok
    assert plan2.undershoot_rad == pytest.approx(plan0.undershoot_rad, abs=HIGHS_FEASIBILITY_TOL)
    assert plan2.meta["outside_band_rad_s"] <= 1e-6 * amp
    assert obj2 == pytest.approx(obj0, rel=1e-7, abs=HIGHS_FEASIBILITY_TOL)
    assert plan2.y[-1] == pytest.approx(plan0.y[-1], abs=HIGHS_FEASIBILITY_TOL)
    if unstable_zeros(new):
        assert new.solves < old.solves
    else:  # minimum phase: nothing to skip, the old search itself
        assert new.solves == old.solves and _same_bits(plan2, plan0)

    # the floor is below the undershoot of every plan solved that kept its band
    zs = unstable_zeros(old)
    for ts, plan in seen:
        if plan.ok and plan.meta["outside_band_rad_s"] <= 1e-6 * amp:
            assert undershoot_floor(old, amp, ts, zs) <= plan.undershoot_rad, ts


TABLE_CASES = [("nmp-file", (5.0, 60.0, 10.0, 2.0)), ("thesis-roll", (5.0, 60.0, 10.0, 2.0)),
               ("f16-lateral", (5.0, 60.0, 2.0))]


@pytest.mark.parametrize(("model", "sizes"), TABLE_CASES, ids=[m for m, _ in TABLE_CASES])
def test_each_leg_size_gets_the_settling_time_of_its_own_step(model: str, sizes: tuple[float, ...]) -> None:
    # the table (begun, as the worker begins it, with the 30 deg step's time) against a search of its
    # own for each smaller size on a fresh planner: the same time, after no more solves (fewer where
    # the sizes already searched bound it); a larger size: the 30 deg step's, after no solve
    p = _planner(model)
    ts30, _ = choose_settle_s(p, math.radians(30.0), BUDGET, skip=True)
    table = SettleTable(p, BUDGET, math.radians(30.0), ts30)
    got = {30.0: ts30}
    for deg in sizes:
        fresh = _planner(model)
        want, _ = choose_settle_s(fresh, math.radians(deg), BUDGET, skip=True) if deg < 30.0 else (ts30, None)
        before = p.solves
        got[deg] = table.settle_for(math.radians(deg), 99.0)
        print(f"\n{model} {deg:g} deg: {got[deg]:g} s after {p.solves - before} solves "
              f"({fresh.solves} in a search of its own)")
        assert got[deg] == want
        assert p.solves - before <= (fresh.solves if deg < 30.0 else 0)
        # asked again: no solve
        before = p.solves
        assert table.settle_for(-math.radians(deg), 99.0) == got[deg]
        assert p.solves == before
    times = [got[d] for d in sorted(got)]
    assert times == sorted(times)  # never sooner for a larger step
    assert table.settle_for(0.5 * p.settings.min_leg_rad, 99.0) == 99.0  # a hold: the default


def test_the_right_half_plane_file_settles_a_small_step_sooner_than_a_large_one() -> None:
    # a 5 deg step has six times the actuator a 30 deg step has, relative to its size: planned for the
    # 30 deg step's time it settled in 3.8 s, where its own budget allows 2.5 s
    p = _planner("nmp-file")
    ts30, _ = choose_settle_s(p, math.radians(30.0), BUDGET, skip=True)
    table = SettleTable(p, BUDGET, math.radians(30.0), ts30)
    amp = math.radians(5.0)
    req = {"id": 1, "x0": [0.0] * p.m, "ref": [amp] * p.nk, "u_prev": 0.0, "y_off": 0.0, "gain": 1.0,
           "y_now": 0.0, "r_before": 0.0, "since": 0.0, "settle": ts30}
    ans = _solve(p, req, table)
    old = _solve(p, req)
    print(f"\n5 deg: planned for {ans['settle']:g} s (the 30 deg step's {ts30:g} s), undershoot "
          f"{100 * ans['undershoot'] / amp:.3f} % ({100 * old['undershoot'] / amp:.3f} %)")
    assert ans["status"] == "optimal" and ans["tries"] == 1
    assert ans["settle"] < ts30 and ans["settle"] == table.settle_for(amp, 0.0)
    assert ans["undershoot"] <= BUDGET * amp


def test_the_floor_is_the_lps_own_bound_where_the_actuator_has_no_limits() -> None:
    # (-s + 0.5) / ((s + 1)(s + 2)) behind no lag, an aileron without deflection or rate limits: the
    # roll's samples can follow any sequence that keeps the zero's constraint, so the LP's least
    # undershoot is the floor itself (up to its tie-breakers)
    s = PlannerSettings(dt_s=0.1, horizon_s=25.0, aileron_limit_rad=1e3, rate_limit_rad_s=1e6,
                        time_constant_s=0.0, bank_limit_rad=1e3)
    p = RollPlanner([-1.0, 0.5], [1.0, 3.0, 2.0], s)
    zs = unstable_zeros(p)
    assert len(zs) == 1 and zs[0] == pytest.approx(math.exp(0.5 * s.dt_s), rel=1e-3)
    amp = math.radians(30.0)
    ratios = []
    for ts in (0.5, 1.0, 2.0):
        plan = p.solve(np.zeros(p.m), np.full(p.nk, amp), r_before=0.0, settle_s=ts)
        assert plan.ok and plan.meta["outside_band_rad_s"] <= 1e-6 * amp
        floor = undershoot_floor(p, amp, ts, zs)
        assert floor <= plan.undershoot_rad
        ratios.append(plan.undershoot_rad / floor)
    assert min(ratios) <= 1.001, ratios


def test_no_floor_where_no_wrong_way_is_counted() -> None:
    p = _planner("thesis-roll")
    assert undershoot_floor(p, math.radians(30.0), 5.0) > 0.0
    assert undershoot_floor(p, 0.5 * p.settings.min_leg_rad, 5.0) == 0.0  # a hold, not a leg
    assert undershoot_floor(p, math.radians(30.0), 0.81 * p.settings.horizon_s + 100.0) == 0.0
    assert unstable_zeros(_planner("f16-lateral")) == []
    assert unstable_zeros(_planner("mp-file")) == []
    # a right-half-plane zero cancelled by a pole is no zero of the roll's transfer function
    cancelled = RollPlanner([1.0, -0.5], [1.0, 0.5, -0.5], p.settings)  # (s - 0.5) / ((s - 0.5)(s + 1))
    assert unstable_zeros(cancelled) == []


def test_the_solver_process_builds_from_the_flight_s_matrices_without_scipy() -> None:
    # the flight process sends its model_zoh of the planner's model (scipy is loaded there anyway):
    # the planner built from them is the one built from num/den, to the bit, and the solver
    # process's imports never reach scipy (80 ms of its start)
    import subprocess
    import sys

    from companion.planner import PlannerSettings, RollPlanner, model_zoh

    num, den = (-1.0, 0.5), (1.0, 2.0, 1.0, 0.0)
    s = PlannerSettings(dt_s=0.1, horizon_s=25.0)
    a = RollPlanner(num, den, s)
    b = RollPlanner(num, den, s, sampled=[np.asarray(v).tolist() for v in model_zoh(num, den, s.dt_s, s.time_constant_s)])
    for x, y in ((a.ad, b.ad), (a.bd, b.bd), (a.c, b.c)):
        assert x.tobytes() == y.tobytes()
    code = ("import sys, companion._plan_worker, companion.planner as p; "
            "p.RollPlanner((1.0,), (1.0, 1.0, 0.0), sampled=([[1.0]], [0.1], [1.0])); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
