"""The causal limit LP (tools.design.causal_limit): against Middleton's bound, issue 11's figures, python-control."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from lp_tolerance import HIGHS_FEASIBILITY_TOL, output_tolerance

from protocol.sampling import zoh
from tools.design.causal_limit import (
    SETTLING_TIMES_S,
    THESIS_ROLL_LIMIT_PCT,
    LimitProblem,
    RateModel,
    against_limit,
    has_rhp_zero,
    limit_pct_at,
    plant_with_actuator,
    solve_limit,
    times_the_limit,
)
from tools.design.limits import undershoot_bound
from tools.design.models import aileron_actuator_tf, f16_roll_tf, thesis_roll_tf

Z_SLOW = 0.2497  # rad/s, the slow RHP zero of thesis-roll (README, eq. 4.3.9)
TOL = HIGHS_FEASIBILITY_TOL  # a row or bound of the LP holds to this (tests/lp_tolerance.py)


def _y_tol(p: LimitProblem) -> float:
    """How far the roll re-simulated from a solution's aileron may be from the LP's own roll."""
    a, b, c = plant_with_actuator(p.num, p.den, p.time_constant_s)
    return output_tolerance(zoh(a, b, p.dt_s)[0], c)

# Issue 11 "The limit, as a fact to compute" (ZOH 0.1 s, 70 s horizon, 30 deg step): ts -> %.
ISSUE_11 = {8.0: 23.5, 10.0: 12.6, 12.0: 7.1, 15.0: 3.2, 18.0: 1.45, 22.0: 0.5}


@pytest.fixture(scope="module")
def solutions() -> dict[float, object]:
    p = LimitProblem()
    return {ts: solve_limit(p, ts) for ts in (6.0, 8.0, 10.0, 12.0, 15.0, 18.0, 22.0, 25.0)}


def test_at_or_above_middleton_everywhere(solutions):
    # property: the LP is over all aileron sequences, so no sequence beats the integral bound
    for ts, sol in solutions.items():
        assert sol.status == "optimal"
        bound = 100 * float(undershoot_bound(ts, Z_SLOW))
        assert sol.undershoot_pct >= bound * (1 - 1e-3), ts


def test_shipped_curve_at_or_above_middleton_at_every_settling_time():
    # the shipped curve (recomputed in test_shipped_table_is_the_lp) at all 20 settling times, 6-25 s
    for ts, pct in THESIS_ROLL_LIMIT_PCT.items():
        bound = 100 * float(undershoot_bound(ts, Z_SLOW))
        assert pct >= bound, ts
        if 10.0 <= ts <= 22.0:
            assert pct <= 1.5 * bound, ts


def test_within_half_of_middleton_at_10_to_22_s(solutions):
    # issue 11: within 50 % of Middleton's bound from 10 s to 22 s (about 1.44x at 10 s)
    for ts in (10.0, 12.0, 15.0, 18.0, 22.0):
        ratio = solutions[ts].undershoot_pct / (100 * float(undershoot_bound(ts, Z_SLOW)))
        assert ratio <= 1.5, (ts, ratio)
    assert solutions[10.0].undershoot_pct / (100 * float(undershoot_bound(10.0, Z_SLOW))) == pytest.approx(1.44, abs=0.03)


def test_issue_11_figures(solutions):
    for ts, pct in ISSUE_11.items():
        assert solutions[ts].undershoot_pct == pytest.approx(pct, rel=0.06), ts


def test_solution_meets_its_constraints_through_python_control(solutions):
    # oracle independent of the hand-written canonical form: python-control simulates G behind the lag
    sol = solutions[15.0]
    p = LimitProblem()
    g = ct.c2d(thesis_roll_tf() * aileron_actuator_tf(), p.dt_s, "zoh")
    y = ct.forced_response(g, T=sol.t_s[:-1], U=sol.u).outputs
    # the LP's variables are per unit step: its bounds and rows hold to TOL there, its roll
    # re-simulated from the aileron to the residuals summed through the model's memory
    assert np.max(np.abs(y - sol.y[:-1])) <= _y_tol(p)
    assert np.max(np.abs(sol.u)) <= 21.5 / 30.0 + TOL
    assert np.max(np.abs(np.diff(np.r_[0.0, sol.u]))) <= 80.0 * p.dt_s / 30.0 + TOL
    after = sol.t_s >= 15.0
    assert np.all(np.abs(sol.y[after] - 1.0) <= 0.02 + TOL)
    assert -sol.y.min() == pytest.approx(sol.undershoot, abs=1e-9)


def test_surface_rate_model_is_stricter():
    p = LimitProblem()
    loose = solve_limit(p, 12.0)
    strict = solve_limit(p, 12.0, rate_model=RateModel.SURFACE)
    assert strict.undershoot >= loose.undershoot - TOL  # a subset of the loose one's sequences
    assert strict.undershoot <= 1.15 * loose.undershoot
    # with the surface rate model the lag's initial rate |u_k - delta_k| / tau stays within 80 deg/s
    tau = p.time_constant_s
    g = ct.c2d(ct.ss(aileron_actuator_tf()), p.dt_s, "zoh")
    delta = ct.forced_response(g, T=strict.t_s[:-1], U=strict.u).outputs
    assert np.max(np.abs(strict.u - delta)) <= 80.0 * tau / 30.0 + _y_tol(p)  # delta re-simulated


def test_preview_20s_at_8s_is_about_a_tenth_of_a_percent():
    sol = solve_limit(LimitProblem(preview_s=20.0), 8.0)
    assert sol.status == "optimal"
    assert sol.undershoot_pct < 0.2  # issue 11: about 0.1 %
    assert sol.t_s[0] == pytest.approx(-20.0)


def test_minimum_phase_model_has_no_limit():
    g = f16_roll_tf()
    num = tuple(float(v) for v in g.num[0][0])
    den = tuple(float(v) for v in g.den[0][0])
    assert not has_rhp_zero(num)
    assert has_rhp_zero(tuple(float(v) for v in thesis_roll_tf().num[0][0]))
    sol = solve_limit(LimitProblem(num=num, den=den), 10.0)
    assert sol.status == "optimal"
    assert sol.undershoot < TOL  # no undershoot, to the LP's tolerance


def test_shipped_table_is_the_lp():
    p = LimitProblem()
    for ts in (7.0, 14.0, 25.0):
        # the table is rounded to 1e-4 %; the undershoot is the LP's objective here, exact to
        # its tolerance (1e-5 %): 1e-3 % leaves a tenfold margin over both
        assert solve_limit(p, ts).undershoot_pct == pytest.approx(THESIS_ROLL_LIMIT_PCT[ts], abs=1e-3)
    assert tuple(THESIS_ROLL_LIMIT_PCT) == SETTLING_TIMES_S


def test_times_the_limit():
    # at a tabulated point the interpolation is the table itself
    assert limit_pct_at(15.0) == pytest.approx(THESIS_ROLL_LIMIT_PCT[15.0])
    assert times_the_limit(15.0, 2 * THESIS_ROLL_LIMIT_PCT[15.0]) == pytest.approx(2.0)
    # between points: between the neighbours, monotone
    mid = limit_pct_at(15.5)
    assert THESIS_ROLL_LIMIT_PCT[16.0] < mid < THESIS_ROLL_LIMIT_PCT[15.0]
    # issue 11: the thesis PI (18.1 s, 35.9 %) is about 25x the limit
    assert times_the_limit(18.1, 35.9) == pytest.approx(25.0, rel=0.05)
    assert math.isnan(times_the_limit(30.0, 1.0))
    assert math.isnan(times_the_limit(math.nan, 1.0))
    a = against_limit(12.0, 2 * THESIS_ROLL_LIMIT_PCT[12.0])
    assert a["x_the_limit"] == pytest.approx(2.0) and "2.00 x the limit" in a["text"]
    assert "n/a" in against_limit(40.0, 8.0)["text"]
    assert "minimum phase" in against_limit(10.0, 1.0, model="f16-lateral")["text"]
    # another amplitude solves the LP: a 10 deg step leaves the aileron more room, so less undershoot
    assert against_limit(10.0, 10.0, amplitude_deg=10.0)["limit_pct"] < THESIS_ROLL_LIMIT_PCT[10.0]


def test_bad_problem_is_refused():
    with pytest.raises(ValueError, match="amplitude_deg"):
        LimitProblem(amplitude_deg=0.0)
    with pytest.raises(ValueError, match="settling_time_s"):
        solve_limit(LimitProblem(), 0.0)
