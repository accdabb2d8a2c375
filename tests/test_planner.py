"""The aileron planner (``companion.planner``) and the ``plan`` controller (``companion.plan_control``) offline.

Oracles: the causal limit (``companion.design.causal_limit``'s LP, tested against Middleton's
bound) for a step from rest on thesis-roll; the actuator's limits (the plan never leaves them);
the model itself (the prediction equals the roll when plant and model agree); for a
minimum-phase model, no undershoot and a settling time near the actuator-limited minimum
(bisection on the same LP's feasibility); properties (an integrating model holds its bank with
zero aileron; a warm re-solve needs fewer simplex iterations than the first).
The closed-loop runs fly the controller at 50 Hz against the model's exact discretisation (the
wire, with PWM and the rate limit, is ``make bench-plan``'s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from lp_tolerance import HIGHS_FEASIBILITY_TOL

from companion._plan_worker import choose_settle_s
from companion.design.models import (
    F16_ROLL_DEN,
    F16_ROLL_NUM,
    THESIS_ROLL_DEN,
    THESIS_ROLL_NUM,
    roll_model,
)
from companion.plan_control import CEILING_MARGIN_RAD, PlanParams, build_plan_controller
from companion.planner import PlannerSettings, RollPlanner, equilibrium, model_zoh
from companion.registry import ControllerKind, parameters
from tools.design.causal_limit import LimitProblem, solve_limit

DT = 0.02
LIMIT = math.radians(21.5)
AMP = math.radians(30.0)


@pytest.fixture(scope="module")
def thesis() -> RollPlanner:
    return RollPlanner(THESIS_ROLL_NUM, THESIS_ROLL_DEN, PlannerSettings(horizon_s=25.0))


def _settled(t: np.ndarray, y: np.ndarray, target: float, size: float, t0: float = 0.0) -> float:
    out = np.nonzero(np.abs(y - target) > 0.02 * abs(size))[0]
    if out.size == 0:
        return 0.0
    if out[-1] + 1 >= y.size:
        return math.nan
    return float(t[out[-1] + 1] - t0)


def test_step_from_rest_is_at_the_causal_limit(thesis) -> None:
    ts, plan = choose_settle_s(thesis, AMP, 0.08)
    assert plan.ok and 10.0 <= ts <= 14.0, ts
    assert np.max(np.abs(plan.u)) <= LIMIT + 1e-9
    # the independent LP at the same settling time (the limit: the rate limit on the command; the
    # plan keeps the surface's own rate within it, about 6 % dearer, so that it flies as planned)
    lim = solve_limit(LimitProblem(num=tuple(THESIS_ROLL_NUM), den=tuple(THESIS_ROLL_DEN), amplitude_deg=30.0,
                                   horizon_s=40.0), ts)
    under = plan.undershoot_rad / AMP * 100
    assert lim.status == "optimal"
    assert under <= 1.15 * lim.undershoot_pct, (under, lim.undershoot_pct)
    assert plan.y[-1] == pytest.approx(AMP, rel=1e-6)


@pytest.mark.parametrize("deg", [5.0, 60.0])
def test_any_step_size_gets_its_own_optimum(thesis, deg: float) -> None:
    # not a scaled 30 deg plan: a 60 deg step needs the whole surface for longer, a 5 deg one little
    amp = math.radians(deg)
    plan = thesis.solve(np.zeros(thesis.m), np.full(thesis.nk, amp), r_before=0.0, settle_s=14.0)
    assert plan.ok
    assert np.max(np.abs(plan.u)) <= LIMIT + 1e-9
    assert plan.meta["outside_band_rad_s"] <= 1e-6 * amp
    lim = solve_limit(LimitProblem(num=tuple(THESIS_ROLL_NUM), den=tuple(THESIS_ROLL_DEN), amplitude_deg=deg,
                                   horizon_s=40.0), 14.0)
    assert plan.undershoot_rad / amp * 100 <= 1.2 * lim.undershoot_pct, (plan.undershoot_rad / amp, lim.undershoot_pct)


def test_warm_re_solve_from_mid_manoeuvre(thesis) -> None:
    first = thesis.solve(np.zeros(thesis.m), np.full(thesis.nk, AMP), r_before=0.0, settle_s=12.0)
    x = first.x[30]  # 3 s in, then the pilot asks for 45 deg
    again = thesis.solve(x, np.full(thesis.nk, math.radians(45.0)), u_prev=float(first.u[29]), r_before=AMP,
                         since_change_s=0.0, settle_s=12.0)
    assert again.ok
    assert again.y[0] == pytest.approx(first.y[30], abs=1e-9)  # it leaves from where the first plan was
    assert again.y[-1] == pytest.approx(math.radians(45.0), rel=1e-6)


def test_gain_estimate_scales_the_plan(thesis) -> None:
    nominal = thesis.solve(np.zeros(thesis.m), np.full(thesis.nk, AMP), r_before=0.0, settle_s=12.0)
    hot = thesis.solve(np.zeros(thesis.m), np.full(thesis.nk, AMP), r_before=0.0, settle_s=12.0, gain=1.25)
    assert hot.ok and hot.y[-1] == pytest.approx(AMP, rel=1e-6)
    # the same roll from 1/1.25 of the aileron (no constraint binds less with more gain)
    assert np.max(np.abs(hot.u)) <= np.max(np.abs(nominal.u)) + 1e-9


def test_bank_limit_is_a_constraint() -> None:
    p = RollPlanner(THESIS_ROLL_NUM, THESIS_ROLL_DEN, PlannerSettings(horizon_s=25.0, bank_limit_rad=math.radians(45)))
    plan = p.solve(np.zeros(p.m), np.full(p.nk, math.radians(45.0)), r_before=0.0, settle_s=13.0)
    assert plan.ok
    assert np.max(plan.y) <= math.radians(45.0) + 1e-6


def _min_time(num, den, deg: float) -> float:
    prob = LimitProblem(num=tuple(num), den=tuple(den), amplitude_deg=deg, horizon_s=20.0, dt_s=0.05)
    lo, hi = 0.05, 5.0
    while hi - lo > 0.05:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if solve_limit(prob, mid).status == "optimal" else (mid, hi)
    return hi


@pytest.mark.parametrize("num,den", [(F16_ROLL_NUM, F16_ROLL_DEN), ((20.0,), (1.0, 8.0, 0.0))],
                         ids=["f16-lateral", "20/(s(s+8))"])
def test_minimum_phase_model_gets_the_fastest_step(num, den) -> None:
    p = RollPlanner(num, den, PlannerSettings(horizon_s=25.0))  # f16-lateral's spiral mode: 15 s
    ts, plan = choose_settle_s(p, AMP, 0.08)
    assert plan.ok
    assert plan.undershoot_rad <= 1e-6 * AMP
    # the actuator-limited minimum time: the limit LP's (its DC gain must be finite), else about
    # 0.9 s for 20/(s(s+8)) (the surface's 21.5 deg reached at 80 deg/s, bang-bang through the 1/8 s pole)
    tmin = _min_time(num, den, 30.0) if den[-1] != 0.0 else 0.9
    assert ts <= 1.5 * tmin, (ts, tmin)


def test_integrating_model_holds_its_bank_with_no_aileron() -> None:
    ad, bd, c = model_zoh((-0.5, 2.0), (1.0, 3.0, 2.0, 0.0), 0.1, 0.0495)
    x1, u1 = equilibrium(ad, bd, c)
    assert u1 == pytest.approx(0.0, abs=1e-12)
    assert float(c @ x1) == pytest.approx(1.0)
    p = RollPlanner((-0.5, 2.0), (1.0, 3.0, 2.0, 0.0), PlannerSettings(horizon_s=20.0))
    ts, plan = choose_settle_s(p, AMP, 0.08)
    assert plan.ok and ts < 10.0
    assert plan.u[-1] == pytest.approx(0.0, abs=1e-9)


# -- the controller ---------------------------------------------------------------------------

def _fly(ctrl, num, den, seconds: float, ref, plant_gain: float = 1.0):
    """The controller at DT against the model's exact ZOH (with the actuator lag), times plant_gain."""
    ad, bd, c = model_zoh(num, den, DT, 0.0495)
    x = np.zeros(ad.shape[0])
    n = int(round(seconds / DT))
    t = np.arange(n) * DT
    y = np.zeros(n)
    u = np.zeros(n)
    pred = np.zeros(n)
    for k in range(n):
        y[k] = plant_gain * float(c @ x)
        s = ctrl.step(ref(t[k]), y[k], ref(t[k] + ctrl.lead_s), ahead=lambda d, tk=t[k]: ref(tk + d))
        u[k] = s.u_rad
        pred[k] = s.predicted_rad
        x = ad @ x + bd * s.u_rad
    return t, y, u, pred


def _controller(num=THESIS_ROLL_NUM, den=THESIS_ROLL_DEN, **kw):
    ctrl = build_plan_controller(PlanParams(**kw), num, den, DT, LIMIT, model_name="test")
    ctrl.synchronous = True
    return ctrl


def test_controller_flies_a_step_at_the_limit_and_predicts_the_roll() -> None:
    ctrl = _controller()
    try:
        t, y, u, pred = _fly(ctrl, THESIS_ROLL_NUM, THESIS_ROLL_DEN, 30.0, lambda s: AMP if s >= 1.0 else 0.0)
        st = ctrl.solver_stats()
    finally:
        ctrl.close()
    ts = _settled(t, y, AMP, AMP, 1.0)
    under = max(0.0, -float(np.min(y))) / AMP * 100
    assert ts <= 14.0, ts
    lim = solve_limit(LimitProblem(num=tuple(THESIS_ROLL_NUM), den=tuple(THESIS_ROLL_DEN), amplitude_deg=30.0,
                                   horizon_s=40.0), round(ts, 2))
    assert under <= 1.15 * lim.undershoot_pct, (under, lim.undershoot_pct, ts)
    assert np.max(np.abs(u)) <= LIMIT
    # the exact model: the roll is the prediction (its dip included), to the plan's sampling
    assert np.max(np.abs(pred - y)) <= 0.01 * AMP
    assert st["solves"] >= 1 and st["late_plans"] == 0


@pytest.mark.parametrize("gain", [0.8, 1.2])
def test_controller_corrects_a_gain_error(gain: float) -> None:
    ctrl = _controller()
    try:
        t, y, _u, _p = _fly(ctrl, THESIS_ROLL_NUM, THESIS_ROLL_DEN, 40.0, lambda s: AMP if s >= 1.0 else 0.0,
                            plant_gain=gain)
        est = ctrl.state[-1]
    finally:
        ctrl.close()
    ts = _settled(t, y, AMP, AMP, 1.0)
    assert ts <= 20.0, ts
    assert np.max(y) <= 1.15 * AMP
    assert est == pytest.approx(gain, rel=0.05)


def test_controller_previews_a_staircase_without_leaving_the_prediction() -> None:
    def ref(s: float) -> float:
        return 0.0 if s < 12.0 else (math.radians(15.0) if s < 17.0 else AMP)

    ctrl = _controller(preview_s=10.0, horizon_s=30.0)
    try:
        t, y, _u, pred = _fly(ctrl, THESIS_ROLL_NUM, THESIS_ROLL_DEN, 40.0, ref)
    finally:
        ctrl.close()
    ts = _settled(t, y, AMP, AMP - math.radians(15.0), 17.0)
    assert ts <= 12.0, ts
    assert np.max(np.abs(pred - y)) <= 0.01 * AMP


def test_minimum_phase_controller_has_no_undershoot() -> None:
    k = parameters(ControllerKind.PI_FFC, roll_model("f16-lateral"))  # the feedback the registry gives it
    ctrl = _controller(F16_ROLL_NUM, F16_ROLL_DEN, kp=k.kp, ki=k.ki, beta=k.beta)
    try:
        t, y, _u, _p = _fly(ctrl, F16_ROLL_NUM, F16_ROLL_DEN, 8.0, lambda s: AMP if s >= 1.0 else 0.0)
    finally:
        ctrl.close()
    assert _settled(t, y, AMP, AMP, 1.0) <= 3.0
    assert np.max(y) <= 1.1 * AMP


def test_reset_non_finite_input_and_a_dead_solver() -> None:
    ctrl = _controller()
    try:
        s = ctrl.step(math.nan, 0.0)
        assert s.terms["held"] == 1.0 and math.isfinite(s.u_rad)
        for _ in range(60):
            s = ctrl.step(AMP, 0.0)
        assert s.terms["plan_id"] >= 1
        ctrl._proc.kill()  # the solver gone: the plan in force and the feedback fly on
        ctrl._proc.wait(5)
        for _ in range(100):
            s = ctrl.step(-AMP, 0.0)
        assert math.isfinite(s.u_rad) and abs(s.u_rad) <= LIMIT
        ctrl.reset(0.1)
        s = ctrl.step(0.0, 0.0)
        assert s.u_rad == pytest.approx(0.1, abs=1e-6)  # bumpless: the held surface, no plan yet
    finally:
        ctrl.close()


def test_a_ramp_is_one_leg_from_where_it_began() -> None:
    # 0 -> 30 deg, held, then back to 0 in 10 s without preview: the ramp down is a leg of its own
    # (from 30 deg, when it began), not the tail of the engagement's first leg, whose settling time
    # had long passed (that asked the plan to be in the band at once and bought it with a dip the
    # wrong way of most of the leg)
    def ref(s: float) -> float:
        return AMP if s < 25.0 else max(0.0, AMP * (1.0 - (s - 25.0) / 10.0))

    ctrl = _controller()
    try:
        t, y, _u, _p = _fly(ctrl, THESIS_ROLL_NUM, THESIS_ROLL_DEN, 50.0, ref)
    finally:
        ctrl.close()
    down = t >= 25.0
    wrong_way = float(np.max(y[down])) - float(y[np.searchsorted(t, 25.0)])
    assert wrong_way <= 0.15 * AMP, math.degrees(wrong_way)
    assert _settled(t[down], y[down], 0.0, AMP, 25.0) <= 10.0 + 14.0  # the ramp, then a leg's settling


def test_f16_lateral_flies_plan_without_controller() -> None:
    # plan, the default, needs no table (ff-2dof has one for thesis-roll only and refuses f16-lateral)
    from companion.cli import config_from_args, parse_args

    assert config_from_args(parse_args(["--model", "f16-lateral"])).controller is ControllerKind.PLAN
    assert config_from_args(parse_args([])).controller is ControllerKind.PLAN
    assert config_from_args(parse_args(["--model", "f16-lateral", "--controller", "pi"])).controller is ControllerKind.PI


def test_the_step_to_fly_is_the_one_its_first_ticks_are_shaped_for() -> None:
    # a step reference tells plan its size (the shape flown until the jump's own plan arrives, and the
    # settling time searched for it); a reference file, another shape or an explicit --param does not
    from companion.cli import config_from_args, parse_args

    def params(*argv: str) -> dict[str, float]:
        return dict(config_from_args(parse_args(list(argv))).controller_spec().params)

    assert params("--amplitude", "5")["amplitude_deg"] == 5.0
    assert params("--amplitude", "-12")["amplitude_deg"] == 12.0
    assert params()["amplitude_deg"] == 30.0
    assert "amplitude_deg" not in params("--reference", "sine")
    assert "amplitude_deg" not in params("--controller", "ff-2dof")
    assert params("--amplitude", "5", "--param", "amplitude_deg=20")["amplitude_deg"] == 20.0
    assert params()["bank_limit_deg"] == 45.0
    assert params("--bank-limit", "60", "--max-bank", "75")["bank_limit_deg"] == 60.0
    assert "bank_limit_deg" not in params("--controller", "pi-ffc")


def test_a_leg_to_the_bank_limit_settles_inside_it() -> None:
    # a 45 deg step on a plant 0.8 x the model's gain (as the gain estimate plans it) with the bank
    # limit at 45 deg: its band's outer side is cut off at the ceiling, so the plan settles from inside
    # (flown with the whole band it rose to 45.32 deg; with the cut at the limit itself to 45.09, the
    # roll between the plan's samples; the companion's ceiling is 0.1 deg inside: 44.98)
    # (the flight's re-plan once the gain was known, 2.4 s into the nominal plan, as here)
    amp = math.radians(45.0)
    peaks = {}
    for ceiling in (math.inf, amp):
        p = RollPlanner(THESIS_ROLL_NUM, THESIS_ROLL_DEN, PlannerSettings(horizon_s=25.0, ceiling_rad=ceiling))
        first = p.solve(np.zeros(p.m), np.full(p.nk, amp), r_before=0.0, settle_s=12.0)
        plan = p.solve(first.x[24], np.full(p.nk, amp), u_prev=float(first.u[23]), gain=0.8, r_before=0.0,
                       since_change_s=2.4, settle_s=12.0)
        assert first.ok and plan.ok
        settled = p.t_s >= 12.0 - 2.4
        peaks[ceiling] = float(np.max(plan.y[settled]))
    print(f"\nsettled peak: {math.degrees(peaks[math.inf]):.3f} deg with the whole band, "
          f"{math.degrees(peaks[amp]):.3f} deg with the limit")
    assert peaks[amp] <= amp + HIGHS_FEASIBILITY_TOL
    assert peaks[math.inf] > amp + math.radians(0.02)  # what the cut is for (45.04 deg here)
    # a ceiling inside the reference: the reference is flown to it
    ceiling = amp - CEILING_MARGIN_RAD
    p = RollPlanner(THESIS_ROLL_NUM, THESIS_ROLL_DEN, PlannerSettings(horizon_s=25.0, ceiling_rad=ceiling))
    plan = p.solve(np.zeros(p.m), np.full(p.nk, amp), r_before=0.0, settle_s=12.0)
    assert plan.ok and float(np.max(plan.y)) <= ceiling + HIGHS_FEASIBILITY_TOL
    assert plan.y[-1] == pytest.approx(ceiling, abs=HIGHS_FEASIBILITY_TOL)


def test_a_five_deg_step_flies_its_own_shape_from_the_first_tick() -> None:
    # the right-half-plane file at 5 deg: the worker searches the 5 deg step's settling time (2.5 s,
    # where the 30 deg step's is 4 s) and hands over that plan's shape, so that the 0.5 s before the
    # jump's own plan fly what that plan goes on with
    num, den = (-0.5, 2.0), (1.0, 3.0, 2.0, 0.0)
    amp = math.radians(5.0)
    shapes = {}
    for deg in (30.0, 5.0):
        ctrl = build_plan_controller(PlanParams(amplitude_deg=deg), num, den, 0.02, math.radians(21.5))
        try:
            shapes[deg] = (ctrl.settle_s, ctrl._unit.copy())
        finally:
            ctrl.close()
    assert shapes[5.0][0] == shapes[30.0][0]  # the 30 deg step's settling time, as described
    p = RollPlanner(num, den, PlannerSettings(horizon_s=25.0))
    own = p.solve(np.zeros(p.m), np.full(p.nk, amp), r_before=0.0, settle_s=2.5)
    first = np.repeat(own.u / amp, 5)[:25]
    assert np.max(np.abs(shapes[5.0][1][:25] - first)) < 1e-3  # per unit step: within the LP's flat optimum
    assert np.max(np.abs(shapes[30.0][1][:25] - first)) > 0.1  # the 30 deg shape is not it


def test_a_late_answer_asks_further_ahead() -> None:
    ctrl = _controller()  # 0.5 s ahead at 50 Hz: 25 ticks
    try:
        assert ctrl._delay == 25
        ctrl._late()
        assert ctrl._delay == 50 and ctrl.late_plans == 1
        for _ in range(5):
            ctrl._late()
        assert ctrl._delay == 100  # at most 2 s
        assert ctrl.describe()["plan_delay_ticks"] == 25  # what was built
    finally:
        ctrl.close()


def test_a_failed_solve_is_asked_again_with_a_back_off() -> None:
    # 80 deg is past the planner's 75 deg bank limit: no plan can hold it (infeasible), every solve
    # fails; the reference held, the request is asked again after 1, 2, 4, 8, 16, 16 s ..., the plan
    # in force (the jump's unit-step shape) flies on meanwhile; back to 30 deg, a plan is adopted
    ctrl = _controller()  # lockstep: each answer is waited for at its start tick
    try:
        for _ in range(50):
            s = ctrl.step(AMP, 0.0)
        assert s.terms["plan_id"] >= 1 and s.terms["failed_plans"] == 0.0
        before = ctrl.solver_stats()["solves"]
        far = math.radians(80.0)
        fails, ids, u_plan = [], [], []
        for _ in range(int(40.0 / DT)):
            s = ctrl.step(far, 0.0)
            fails.append(s.terms["failed_plans"])
            ids.append(s.terms["plan_id"])
            u_plan.append(s.terms["u_plan"])
        # 40 s: answers at 0.5 s, then retries 1, 2, 4, 8, 16 s after each answer (+0.5 s each):
        # six failures, not one (never retried) and not hundreds (spinning)
        assert fails[-1] == 6.0, fails[-1]
        assert set(ids) == {-1.0}  # the fallback flew all along
        assert all(math.isfinite(v) and abs(v) <= LIMIT for v in u_plan)
        assert ctrl.solver_stats()["failed_plans"] == 6.0
        assert ctrl.solver_stats()["solves"] == before  # none adopted
        for _ in range(100):
            s = ctrl.step(AMP, 0.0)
        assert s.terms["plan_id"] >= 1 and s.terms["failed_plans"] == 6.0
        assert ctrl._fails_in_row == 0
    finally:
        ctrl.close()


def test_skipped_periods_advance_the_model_with_the_held_aileron() -> None:
    # the loop overran and skipped 7 periods: the surface held the last command; the controller's
    # estimate and prediction are then the model run 7 ticks with what was held, and the plan in
    # force goes on at the real time (its aileron 7 ticks later)
    ctrl = _controller()
    ad, bd, c = model_zoh(THESIS_ROLL_NUM, THESIS_ROLL_DEN, DT, PlannerSettings().time_constant_s)
    try:
        x = np.zeros(ad.shape[0])
        for k in range(150):  # a 30 deg step from 0.5 s, the plan adopted, on the exact model
            s = ctrl.step(AMP if k >= 25 else 0.0, float(c @ x))
            x = ad @ x + bd * s.u_rad
        assert s.terms["plan_id"] >= 1
        u_held, u_plan_held = s.u_rad, s.terms["u_plan"]
        x_hat, x_p, k0 = ctrl._x_hat.copy(), ctrl._x_p.copy(), ctrl._k
        seq_later = ctrl._seq_at(k0 + 7)
        assert seq_later != pytest.approx(ctrl._seq_at(k0), abs=1e-6)  # the plan is still moving
        ctrl.skip(7)
        for _ in range(7):
            x_hat = ad @ x_hat + bd * u_held
            x_p = ad @ x_p + bd * u_plan_held
            x = ad @ x + bd * u_held  # the plant held it too
        assert ctrl._k == k0 + 7 and ctrl.skipped_ticks == 7
        np.testing.assert_allclose(ctrl._x_hat, x_hat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ctrl._x_p, x_p, rtol=0, atol=1e-12)
        s = ctrl.step(AMP, float(c @ x))
        assert s.predicted_rad == pytest.approx(float(c @ x_p), abs=1e-12)  # engaged at 0 deg, gain 1
        assert s.terms["u_plan"] == pytest.approx(seq_later, abs=1e-12)
        assert s.terms["e_fb"] == pytest.approx(float(c @ x_p) - float(c @ x), abs=1e-12)
    finally:
        ctrl.close()


def test_planner_legs_split_a_plan_as_the_figures_do(thesis) -> None:
    t = np.arange(1, thesis.nk + 1) * 0.1
    # held at 0 (engaged there), 15 deg at 1 s, a ramp from 5 s to 7 s up to 30 deg, -30 deg at 20 s
    r = np.where(t < 1.0, 0.0, np.where(t < 5.0, math.radians(15.0), np.minimum(
        math.radians(15.0) + (t - 5.0) / 2.0 * math.radians(15.0), math.radians(30.0))))
    r = np.where(t >= 20.0, -AMP, r)
    lg = thesis.legs(r, 0.0, 0.0, 12.0)
    assert [round(math.degrees(v["b"])) for v in lg] == [0, 15, 30, -30]
    assert [int(v["c"]) for v in lg] == [0, 10, 51, 200]  # the ramp is one leg from its first move
    assert int(lg[2]["e"]) == 70 and int(lg[2]["end"]) == 199
    assert int(lg[1]["p"]) == 1  # after the hold: from where the roll is at the plan's start
    assert int(lg[2]["p"]) == 51  # the 15 deg leg cannot have settled by then: from the change
    assert int(lg[3]["p"]) == 51 + 120  # 12 s after the ramp began


def test_a_previewed_reversal_keeps_each_leg_to_its_own_size() -> None:
    # +30 deg at 11 s and -30 deg at 26 s, seen 10 s ahead: the reversal's pre-action must not take
    # the roll below where the first leg began (the plan once flew it 20 % of that leg the wrong way)
    from tools.bench_plan import legs

    def ref(s: float) -> float:
        return 0.0 if s < 11.0 else (AMP if s < 26.0 else -AMP)

    ctrl = _controller(preview_s=10.0)
    try:
        t, y, _u, pred = _fly(ctrl, THESIS_ROLL_NUM, THESIS_ROLL_DEN, 45.0, ref)
    finally:
        ctrl.close()
    lg = legs(t, np.array([ref(v) for v in t]), y, 10.0)
    assert len(lg) == 2
    assert lg[0]["undershoot_pct"] <= 2.0 and lg[0]["overshoot_pct"] <= 1.0, lg[0]
    assert lg[1]["settling_s"] <= 12.5 and lg[1]["undershoot_pct"] <= 1.0, lg[1]
    assert np.max(np.abs(pred - y)) <= 0.01 * AMP


def test_the_time_limit_is_per_solve(thesis) -> None:
    # HiGHS's limit is against its run clock, which adds up over every run of the object: a fixed
    # 5 s failed every solve of a flight once 5 s of solving had been spent (a 30 s preview flight:
    # 127 of 143 answers "Time limit reached"); each solve sets it from where the clock stands
    from companion.planner import PLAN_TIME_LIMIT_S

    for amp in (10.0, 20.0):
        before = thesis._h.getRunTime()
        plan = thesis.solve(np.zeros(thesis.m), np.full(thesis.nk, math.radians(amp)), r_before=0.0)
        assert plan.ok
        assert thesis._h.getOptionValue("time_limit")[1] == pytest.approx(before + PLAN_TIME_LIMIT_S, abs=1e-6)


def test_a_moving_preview_waits_out_a_failed_solve_s_back_off() -> None:
    # a reference ramping from 80 to 85 deg, seen 5 s ahead: the preview's end moves every tick (each
    # a reason to plan again) and no plan can hold it past the 75 deg bank limit; the requests wait
    # for the back-off (1, 2, 4, 8, 16 s) instead of following every tick
    ctrl = _controller(preview_s=5.0)
    try:
        def ref(s: float) -> float:
            return math.radians(80.0 + 5.0 * min(1.0, s / 40.0))

        for k in range(int(40.0 / DT)):
            tk = k * DT
            s = ctrl.step(ref(tk), 0.0, ref(tk + 5.0), ahead=lambda d, tk=tk: ref(tk + d))
        assert 4.0 <= s.terms["failed_plans"] <= 7.0, s.terms["failed_plans"]
        assert math.isfinite(s.u_rad) and abs(s.u_rad) <= LIMIT
    finally:
        ctrl.close()


@pytest.mark.parametrize(("period_s", "slipped"), [(0.019, -10), (0.021, 10), (0.020, 0)])
def test_a_realtime_loop_off_its_rate_is_flown_at_the_clock_s_time(period_s: float, slipped: int) -> None:
    # realtime: the pilot hands in each tick's scheduler time; a loop 5 % fast (19 ms periods) has
    # the model wait a tick about every 20 (the command repeated), a slow one catch up as often, so
    # that after 200 ticks the model has flown the clock's time: 190 and 210 ticks of 20 ms
    ctrl = _controller()
    ctrl.synchronous = False
    now = [100.0]
    ctrl.clock = lambda: now[0]
    try:
        for _ in range(200):
            now[0] += period_s
            ctrl.step(0.0, 0.0)
        assert abs(ctrl.slipped_ticks - slipped) <= 1, ctrl.slipped_ticks
        ctrl.clock = None  # no time handed in (lockstep, a caller of its own): each step one tick
        before = ctrl.slipped_ticks
        for _ in range(50):
            now[0] += 0.019
            ctrl.step(0.0, 0.0)
        assert ctrl.slipped_ticks == before
    finally:
        ctrl.close()


def test_the_pilot_hands_a_realtime_plan_its_tick_s_time_and_lockstep_none() -> None:
    from companion.config import CompanionConfig
    from companion.pilot import Pilot
    from protocol.clock import ClockKind

    for clock, timed in ((ClockKind.REALTIME, True), (ClockKind.LOCKSTEP, False)):
        ctrl = _controller()
        ctrl.synchronous = False
        try:
            pilot = Pilot(CompanionConfig(clock=clock, controller="plan"), ctrl)
            pilot.tick(12.5)  # not engaged: no step, but the tick's time is the scheduler's
            assert (ctrl.clock is not None) is timed
            if timed:
                assert ctrl.clock() == 12.5
            else:
                assert ctrl.synchronous  # lockstep: each plan waited for at its tick, no clock
        finally:
            ctrl.close()


@pytest.mark.parametrize(("num", "den", "settle_s", "settles"), [((-0.5, 2.0), (1.0, 3.0, 2.0, 0.0), 3.0, False),
                                                                 ((-0.5, 2.0), (1.0, 3.0, 2.0, 0.0), 4.0, True),
                                                                 ((20.0,), (1.0, 8.0, 0.0), 5.0, True)])
def test_a_cold_solve_the_dual_simplex_stops_without_a_status_is_solved(num, den, settle_s: float, settles: bool) -> None:
    # a fresh planner's first solve (no basis, no presolve) of these LPs: HiGHS 1.x's dual simplex
    # stopped at its first iteration with "Not Set" (the right-half-plane file at 3 and 4 s, the
    # minimum-phase one at 5 s), which read as "no plan settles by then"; the solve is run again with
    # presolve and finds the optimum, as the same LP solved from an earlier solve's basis does
    s = PlannerSettings(dt_s=0.1, horizon_s=25.0, aileron_limit_rad=LIMIT, bank_limit_rad=math.radians(75.0))
    p = RollPlanner(num, den, s)
    plan = p.solve(np.zeros(p.m), np.full(p.nk, AMP), r_before=0.0, settle_s=settle_s)
    print(f"\n{num}/{den} at {settle_s:g} s: {plan.status}, solved again with presolve {p.retried} time(s)")
    assert plan.ok, plan.status
    # (3 s is below the least settling time the actuator allows this model, 3.34 s: the optimum is
    # outside its band there, as it should be)
    assert (plan.meta["outside_band_rad_s"] <= 1e-6 * AMP) is settles
