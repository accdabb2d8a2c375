"""Run-time controllers: API, discrete loop vs continuous loop, limits, anti-windup, bumpless, determinism."""

from __future__ import annotations

import dataclasses
import json
import math

import control as ct
import numpy as np
import pytest

from companion import registry
from companion.config import CompanionConfig
from companion.controller import (
    ControllerKind,
    ControllerSpec,
    ControlStep,
    DiscreteController,
    build_controller,
    closed_form,
    default_params,
    simulate_discrete_loop,
)
from companion.design.models import THESIS_ROLL_DEN, THESIS_ROLL_NUM, Model, RollModel, roll_model
from protocol.errors import ConfigError
from tools.design.analysis import step_metrics
from tools.design.ffc import ffc_split, ffc_true_roll_dc
from tools.design.models import roll_tf
from tools.design.realise import zoh_plant

DT = 0.02  # 50 Hz
STEP_TOL = 0.03
LIMIT = math.radians(21.5)


@pytest.fixture(scope="module")
def plant_d() -> tuple[np.ndarray, ...]:
    return zoh_plant(roll_tf("thesis-roll"), DT)


def _run(kind: ControllerKind, amp_rad: float, t_end_s: float, plant_d: tuple[np.ndarray, ...],
         model: str = "thesis-roll", **params: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    c = build_controller(ControllerSpec(kind, model, params), DT)
    n = int(round(t_end_s / DT)) + 1
    return np.arange(n) * DT, simulate_discrete_loop(c, plant_d, np.full(n, amp_rad))


# --- API -------------------------------------------------------------------------------


def test_kinds_and_defaults() -> None:
    assert [k.value for k in ControllerKind] == ["pi", "pi-ffc-thesis", "pi-ffc", "pi-ffc-2dof", "ff-2dof", "pid", "plan"]
    # every kind but ff-2dof and plan (a feed-forward and a model besides their feedback: tests/test_ff2dof.py,
    # tests/test_planner.py) is its closed form
    assert registry.LINEAR_KINDS == tuple(k for k in ControllerKind if k not in (ControllerKind.FF_2DOF, ControllerKind.PLAN))
    assert registry.DEFAULT_KIND is ControllerKind.PLAN
    assert default_params("pi") == {"kp": 0.223, "ki": 0.0143}
    assert default_params(ControllerKind.PI_FFC_THESIS) == {
        "kp": 0.223, "ki": 0.0143, "a1": 5.0, "a2": 1.0, "b1": 6.0, "b2": 10.0, "L": 100.0}
    assert set(default_params("pi-ffc")) == {"kp", "ki", "beta"}
    f16 = default_params("pi", "f16-lateral")
    assert f16["kp"] < 0 and f16["ki"] < 0


def test_spec_rejects_unknown_and_bad_params() -> None:
    with pytest.raises(ConfigError) as e:
        ControllerSpec(ControllerKind.PI, params={"kd": 1.0})
    assert e.value.option == "kd" and "kd" in str(e.value)
    with pytest.raises(ConfigError, match="L"):
        ControllerSpec(ControllerKind.PI_FFC_THESIS, params={"L": -1.0})
    with pytest.raises(ConfigError, match="ki"):
        ControllerSpec(ControllerKind.PI, params={"ki": float("nan")})
    with pytest.raises(ConfigError, match="model"):
        ControllerSpec(ControllerKind.PI, model="cessna")
    with pytest.raises(ConfigError, match="controller"):
        ControllerSpec("lqr")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="dt_s"):
        build_controller(ControllerSpec(ControllerKind.PI), 0.0)
    s = ControllerSpec("pi-ffc", params={"beta": 1})  # type: ignore[arg-type]
    assert s.kind is ControllerKind.PI_FFC and s.params == {"beta": 1.0}
    with pytest.raises(TypeError):
        s.params["beta"] = 0.5  # type: ignore[index]


def test_describe_is_json_and_complete() -> None:
    c = build_controller(ControllerSpec(ControllerKind.PI_FFC_THESIS), DT)
    d = json.loads(json.dumps(c.describe()))
    assert d["kind"] == "pi-ffc-thesis" and d["model"] == "thesis-roll" and d["method"] == "tustin"
    assert d["dt_s"] == DT and d["u_limit_rad"] == pytest.approx(LIMIT)
    assert d["params"]["L"] == 100.0
    n = len(d["A"])
    assert n == 6 and len(d["B"]) == n and len(d["C"]) == 2 and len(d["D"]) == 2
    # the libraries the matrices were computed with: numpy alone (the realisation imports no scipy)
    assert set(d["versions"]) == {"python", "numpy"}


# --- the discrete loop against the continuous one ------------------------------------


@pytest.mark.parametrize("kind", registry.LINEAR_KINDS)
def test_discrete_loop_matches_continuous_at_50_hz(kind: ControllerKind, plant_d: tuple[np.ndarray, ...]) -> None:
    # Tustin controller + ZOH plant at 50 Hz vs the continuous loop, small step (no
    # saturation): within 0.5 % of the step (measured: 0.12 % pi, 2e-5 % pi-ffc-thesis,
    # 0.37 % pi-ffc; ZOH would give 0.14 %, 4e-4 %, 0.22 %).
    g = roll_tf("thesis-roll")
    outs, den = closed_form(ControllerSpec(kind))
    k = ct.tf(outs["u"], den)
    t_cl = ct.feedback(k * g, 1)
    if "u_r" in outs:  # two degrees of freedom, u = K e + K_r r: see test_controller_frontier.py
        t_cl = ct.feedback(g, k) * (k + ct.tf(outs["u_r"], den))
    t, sim = _run(kind, 1e-3, 150.0, plant_d)
    y_c = ct.step_response(t_cl, T=t).outputs.ravel()
    assert np.max(np.abs(sim["y"] / 1e-3 - y_c)) < 5e-3


def test_pi_true_roll_step_info(plant_d: tuple[np.ndarray, ...]) -> None:
    # docs/design.md section 4 (python-control on the continuous loop): rise 8.26 s,
    # settling 18.14 s, undershoot 35.86 %; here on the 50 Hz sampled loop, 30 deg step.
    amp = math.radians(30.0)
    t, sim = _run(ControllerKind.PI, amp, 150.0, plant_d)
    info = ct.step_info(sim["y"] / amp, T=t, yfinal=1.0)
    assert info["RiseTime"] == pytest.approx(8.26, rel=STEP_TOL)
    assert info["SettlingTime"] == pytest.approx(18.14, rel=STEP_TOL)
    assert info["Undershoot"] == pytest.approx(35.86, rel=STEP_TOL)
    assert np.max(np.abs(sim["u"])) < LIMIT, "30 deg step: no saturation"
    assert np.all(np.isnan(sim["aug"])), "pi has no augmented output"


def test_ffc_thesis_augmented_tracks_true_roll_does_not(plant_d: tuple[np.ndarray, ...]) -> None:
    # Table 4.4.1 (augmented output, L = 100): settling min 0.9886, undershoot 0; the true
    # roll settles at G2(0) / (L + G2(0)) = 0.00183 of the step (docs/design.md: the trap).
    amp = math.radians(30.0)
    t, sim = _run(ControllerKind.PI_FFC_THESIS, amp, 300.0, plant_d)
    aug = sim["aug"] / amp
    info = ct.step_info(aug[1:], T=t[1:], yfinal=1.0)
    assert info["SettlingMin"] == pytest.approx(0.9886, rel=STEP_TOL)
    assert aug.min() >= 0.0
    want = ffc_true_roll_dc(ffc_split(roll_tf("thesis-roll")), 100.0)
    assert sim["y"][-1] / amp == pytest.approx(want, rel=0.02)
    assert np.max(np.abs(sim["y"])) / amp < 0.01


def test_pi_ffc_true_roll_settles_with_no_steady_state_error(plant_d: tuple[np.ndarray, ...]) -> None:
    amp = math.radians(30.0)
    t, sim = _run(ControllerKind.PI_FFC, amp, 200.0, plant_d)
    y = sim["y"] / amp
    assert y[-1] == pytest.approx(1.0, abs=1e-4)
    info = ct.step_info(y, T=t, yfinal=1.0)
    assert info["SettlingTime"] < 18.1 and info["SettlingTime"] == pytest.approx(14.37, rel=STEP_TOL)
    assert sim["aug"][-1] / amp == pytest.approx(1.0, abs=1e-4)


def test_f16_pi_flies_its_own_model() -> None:
    pd = zoh_plant(roll_tf("f16-lateral"), DT)
    amp = math.radians(10.0)
    t, sim = _run(ControllerKind.PI, amp, 120.0, pd, model="f16-lateral")
    assert sim["y"][-1] / amp == pytest.approx(1.0, abs=1e-3)
    info = step_metrics(ct.feedback(ct.tf([-0.2115, -0.01783], [1, 0]) * roll_tf("f16-lateral"), 1))
    assert ct.step_info(sim["y"] / amp, T=t, yfinal=1.0)["SettlingTime"] == pytest.approx(info["SettlingTime"], rel=STEP_TOL)


# --- limits, anti-windup, bumpless, non-finite input, determinism -----------------------


@pytest.mark.parametrize("kind", registry.LINEAR_KINDS)
def test_output_limited_and_no_windup(kind: ControllerKind, plant_d: tuple[np.ndarray, ...]) -> None:
    amp = math.radians(90.0)  # saturates the aileron for a long time
    model = "thesis-roll"
    if kind is ControllerKind.PID:
        # its design for thesis-roll is too gentle to reach the limit (0.25 rad at most here), and the
        # reference enters only half its proportional part: f16-lateral's (kp -11.7) winds up
        model, plant_d = "f16-lateral", zoh_plant(roll_tf("f16-lateral"), DT)
    t, sim = _run(kind, amp, 200.0, plant_d, model)
    assert np.all(np.abs(sim["u"]) <= LIMIT) and np.all(np.isfinite(sim["u"]))
    if kind is not ControllerKind.PI_FFC_THESIS:
        assert np.any(np.abs(sim["u_unsat"]) > LIMIT)
    c = build_controller(ControllerSpec(kind, model), DT)
    naive = DiscreteController(c.spec, dataclasses.replace(c.realisation, h=np.zeros_like(c.realisation.h)),
                               c.u_limit_rad, c.terms)
    sim_naive = simulate_discrete_loop(naive, plant_d, np.full(t.size, amp))
    if kind is ControllerKind.PI_FFC_THESIS:
        return  # never reaches the limit for long: nothing to wind up
    # With a winding integrator the roll overshoots further and stays out longer.
    over = np.max(sim["y"]) / amp - 1.0
    over_naive = np.max(sim_naive["y"]) / amp - 1.0
    print(f"\n{kind.value}: overshoot {100 * over:.1f} % with anti-windup, {100 * over_naive:.1f} % without")
    assert over < over_naive - 0.05
    assert abs(sim["y"][-1] / amp - 1.0) < 2e-2


def test_pi_first_step_is_tustin_pi() -> None:
    c = build_controller(ControllerSpec(ControllerKind.PI), DT)
    s = c.step(0.1, 0.0)
    assert s.u_rad == pytest.approx((0.223 + 0.0143 * DT / 2) * 0.1, rel=1e-12)
    assert s.terms["p"] == pytest.approx(0.0223) and s.terms["i"] == pytest.approx(0.0143 * DT / 2 * 0.1)
    assert s.terms["saturated"] == 0.0 and s.terms["held"] == 0.0
    assert s.error_rad == pytest.approx(0.1) and math.isnan(s.augmented_rad)


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_bumpless_reset(kind: ControllerKind) -> None:
    c = build_controller(ControllerSpec(kind), DT)
    u0 = math.radians(3.0)
    c.reset(u0)
    s = c.step(0.2, 0.2)
    assert s.u_rad == pytest.approx(u0, abs=1e-12)
    for _ in range(500):
        s = c.step(0.2, 0.2)
    if kind is not ControllerKind.PI_FFC_THESIS:  # integrating controllers hold u0
        assert s.u_rad == pytest.approx(u0, abs=1e-9)
    c.reset(1.0)  # beyond the limit: clipped
    assert c.step(0.0, 0.0).u_rad == pytest.approx(LIMIT, abs=1e-12)


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_non_finite_input_holds_and_does_not_poison(kind: ControllerKind) -> None:
    a = build_controller(ControllerSpec(kind), DT)
    b = build_controller(ControllerSpec(kind), DT)
    seq = [(0.3, 0.0), (0.3, 0.01), (0.3, 0.02)]
    for r, y in seq[:2]:
        a.step(r, y)
        b.step(r, y)
    last = a.step(0.3, 0.015)
    b.step(0.3, 0.015)
    for bad in [(math.nan, 0.0), (0.3, math.inf), (0.3, -math.inf)]:
        h = a.step(*bad)
        assert h.u_rad == last.u_rad and h.terms["held"] == 1.0
        assert math.isnan(h.error_rad) and math.isnan(h.augmented_rad)
    assert a.step(0.3, 0.02) == b.step(0.3, 0.02), "as if the bad samples were skipped"
    huge = a.step(1e308, -1e308)
    assert math.isfinite(huge.u_rad) and abs(huge.u_rad) <= LIMIT
    assert np.all(np.isfinite(a.state))


def test_step_equality_is_defined_where_nan_can_occur() -> None:
    # a held step carries NaN (no error computed); two such steps are the same step on every Python
    # (3.13's dataclass __eq__ compares field by field, where NaN != NaN)
    nan = math.nan
    held = ControlStep(0.1, 0.1, nan, nan, {"p": nan, "i": 0.1, "saturated": 0.0, "held": 1.0})
    assert held == ControlStep(0.1, 0.1, float("nan"), float("nan"), {"p": float("nan"), "i": 0.1, "saturated": 0.0, "held": 1.0})
    assert held != ControlStep(0.1, 0.1, nan, 0.0, dict(held.terms))
    assert held != ControlStep(0.1, 0.1, nan, nan, {**held.terms, "p": 0.0})
    assert held != ControlStep(0.1, 0.1, nan, nan, {"p": nan, "i": 0.1})
    assert held != ControlStep(0.2, 0.1, nan, nan, dict(held.terms))
    assert held != (0.1, 0.1, nan, nan, held.terms)


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_deterministic_rebuild_is_bit_identical(kind: ControllerKind) -> None:
    rng = np.random.default_rng(7)
    r = rng.normal(0.0, 0.5, 400)
    y = rng.normal(0.0, 0.5, 400)
    y[50] = math.nan
    runs = []
    for _ in range(2):
        c = build_controller(ControllerSpec(kind), DT)
        c.reset(0.01)
        runs.append([c.step(float(ri), float(yi)) for ri, yi in zip(r, y, strict=True)])
    for s1, s2 in zip(*runs, strict=True):
        assert isinstance(s1, ControlStep)
        assert s1.u_rad == s2.u_rad and s1.u_unsat_rad == s2.u_unsat_rad
        assert s1.terms.keys() == s2.terms.keys()
        for k in s1.terms:
            assert s1.terms[k] == s2.terms[k] or (math.isnan(s1.terms[k]) and math.isnan(s2.terms[k]))
    d1 = build_controller(ControllerSpec(kind), DT).describe()
    d2 = build_controller(ControllerSpec(kind), DT).describe()
    assert d1 == d2


# --- the registry: one entry per kind ---------------------------------------------------

@pytest.mark.parametrize("kind", list(ControllerKind))
def test_every_kind_is_one_registry_entry(kind: ControllerKind) -> None:
    e = registry.entry(kind)
    assert e.kind is kind and e.summary
    assert set(default_params(kind)) == set(e.param_names)
    c = build_controller(ControllerSpec(kind), DT)
    s = c.step(0.1, 0.0)
    assert list(s.terms) == [*e.terms, "saturated", "held"], "the step reports exactly the terms the entry names"
    assert list(c.step(math.nan, 0.0).terms) == list(s.terms)
    # property: the recorded augmentation is y + w exactly where the entry has a "w" term
    assert math.isnan(s.augmented_rad) == ("w" not in e.terms)


def test_a_model_given_by_its_transfer_function() -> None:
    # A model that is not built in (e.g. from a model file): no shipped design. pi and pi-ffc are
    # designed by the numpy PI rule (companion.design.pi_rule); a kind without a rule needs every
    # parameter; with them, the controller equals the built-in model's (same G).
    copy = RollModel("my-aircraft", THESIS_ROLL_NUM, THESIS_ROLL_DEN)
    with pytest.raises(ConfigError, match="model") as e:
        ControllerSpec(ControllerKind.PI_FFC_THESIS, model=copy, params={"kp": 0.5})
    assert "missing: ki, a1, a2, b1, b2, L" in str(e.value)
    from companion.design.pi_rule import design_pi_ffc

    designed, _text = design_pi_ffc(THESIS_ROLL_NUM, THESIS_ROLL_DEN)
    assert ControllerSpec(ControllerKind.PI_FFC, model=copy).effective_params() == pytest.approx(designed)
    p = default_params(ControllerKind.PI_FFC)
    mine = build_controller(ControllerSpec(ControllerKind.PI_FFC, model=copy, params=p), DT)
    ref = build_controller(ControllerSpec(ControllerKind.PI_FFC), DT)
    np.testing.assert_array_equal(mine.realisation.a, ref.realisation.a)
    np.testing.assert_array_equal(mine.realisation.c, ref.realisation.c)
    assert mine.describe()["model"] == "my-aircraft"


def test_config_holds_enums() -> None:
    cfg = CompanionConfig(controller="pi", model="f16-lateral")
    assert cfg.controller is ControllerKind.PI and cfg.model is Model.F16_LATERAL
    d = cfg.as_json_dict()
    assert d["controller"] == "pi" and d["model"] == "f16-lateral"
    assert cfg.controller_spec().parameters == registry.parameters("pi", roll_model("f16-lateral"))
    with pytest.raises(ConfigError, match="--controller"):
        CompanionConfig(controller="lqr")
    with pytest.raises(ConfigError, match="--model"):
        CompanionConfig(model="cessna")


def test_cli_builds_the_controller_once(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    # Counted at the one place every controller is made; the run ends with no autopilot (exit 3).
    import signal
    import socket

    from companion import cli

    built = []
    init = DiscreteController.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        init(self, *args, **kwargs)

    monkeypatch.setattr(DiscreteController, "__init__", counting)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rc = cli.main(["--connect", f"udpin:127.0.0.1:{port}", "--connect-timeout", "0.05", "--quiet",
                       "--controller", "pi-ffc-2dof"])
    finally:  # main() installs its own
        for sig, h in handlers.items():
            signal.signal(sig, h)
    assert rc == 3 and len(built) == 1
