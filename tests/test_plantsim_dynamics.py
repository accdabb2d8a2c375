"""The pure simulation core: exact step responses, actuator limits, seeded noise and disturbance."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from step_as_before import StepAsBefore

from plantsim.actuator import AILERON, RUDDER, actuator_step, lag_coefficients
from plantsim.dynamics import Simulation, SimulationConfig
from plantsim.errors import StepError
from plantsim.models import ModelKind, lti_model
from protocol.errors import ConfigError

DT = 0.02


def _roll_step_response(
    kind: ModelKind, actuators: bool, step_deg: float, t_end: float
) -> np.ndarray:
    sim = Simulation(SimulationConfig(model=kind, actuators=actuators), seed=0)
    out = [sim.observation.roll_rad]
    for _ in range(int(round(t_end / DT))):
        out.append(sim.step(math.radians(step_deg), 0.0, DT).roll_rad)
    return np.degrees(out)


def _analytic(kind: ModelKind, with_lag: bool, step_deg: float, t: np.ndarray) -> np.ndarray:
    m = lti_model(kind)
    sys = ct.ss(m.A, m.B[:, :1], m.C[m.roll_output : m.roll_output + 1], 0)
    if with_lag:
        sys = sys * ct.tf([1.0], [AILERON.tau_s, 1.0])  # Table 2.1.2 lag
    y = ct.step_response(sys, T=t).outputs.ravel()
    return y * step_deg * m.roll_output_deg_per_unit


@pytest.mark.parametrize("kind", list(ModelKind))
def test_aileron_step_matches_continuous_response_without_actuator(kind: ModelKind) -> None:
    # oracle: the continuous step response of the model (python-control), at the sample times;
    # tolerance 1e-4 of the step (the issue); ZOH of a constant input is exact, so far tighter
    t = np.arange(0.0, 30.0 + DT / 2, DT)
    y = _roll_step_response(kind, False, 1.0, 30.0)
    np.testing.assert_allclose(y, _analytic(kind, False, 1.0, t), atol=1e-4 * 1.0)
    np.testing.assert_allclose(y, _analytic(kind, False, 1.0, t), atol=1e-9)


@pytest.mark.parametrize("kind", list(ModelKind))
def test_aileron_step_with_actuator_lag_matches_model_times_lag(kind: ModelKind) -> None:
    # a 1 deg step never hits the 80 deg/s rate limit (initial lag rate 1/0.0495 = 20 deg/s), so the
    # plant must be G(s)/(0.0495 s + 1); oracle the continuous response, tolerance 1e-4 of the step
    t = np.arange(0.0, 30.0 + DT / 2, DT)
    y = _roll_step_response(kind, True, 1.0, 30.0)
    np.testing.assert_allclose(y, _analytic(kind, True, 1.0, t), atol=1e-4)


def test_thesis_roll_settles_at_dc_gain() -> None:
    y = _roll_step_response(ModelKind.THESIS_ROLL, True, 1.0, 120.0)
    assert y[-1] == pytest.approx(1.2685 / 0.199, rel=1e-3)  # DC gain 6.374, eq. 4.3.9
    # two real right-half-plane zeros (2.0846, 0.2497): the response changes sign twice on its way
    signs = np.sign(y[1:])
    assert np.count_nonzero(signs[1:] != signs[:-1]) == 2
    assert y.min() < -1.0


def test_actuator_rate_and_deflection_limits() -> None:
    sim = Simulation(SimulationConfig(model="thesis-roll"), seed=0)
    h = 0.001
    prev = 0.0
    max_rate = 0.0
    for _ in range(2000):
        obs = sim.step(math.radians(90.0), math.radians(-90.0), h)
        max_rate = max(max_rate, abs(obs.aileron_rad - prev) / h)
        prev = obs.aileron_rad
    assert max_rate == pytest.approx(AILERON.rate_limit_rad_s, rel=1e-9)  # 80 deg/s
    assert obs.aileron_rad == pytest.approx(AILERON.limit_rad, abs=1e-9)  # +21.5 deg
    assert obs.rudder_rad == pytest.approx(-RUDDER.limit_rad, abs=1e-9)  # -30 deg
    # 21.5 deg at 80 deg/s takes 0.269 s, then the lag closes the rest
    assert math.degrees(sim.surfaces_rad[0]) <= 21.5 + 1e-12


def test_rate_limited_ramp_duration() -> None:
    sim = Simulation(SimulationConfig(), seed=0)
    t_hit = None
    for k in range(1, 400):
        obs = sim.step(AILERON.limit_rad, 0.0, 0.001)
        if t_hit is None and math.degrees(obs.aileron_rad) > 21.5 * 0.9:
            t_hit = k * 0.001
    # ramp at 80 deg/s until the lag takes over near the target: 19.35 deg needs >= 0.242 s
    assert t_hit is not None and t_hit >= 19.35 / 80.0


def test_actuator_step_lag_is_exact() -> None:
    lag = lag_coefficients(AILERON, 0.001)
    end, mean = actuator_step(lag, 0.0, 0.001)
    assert end == pytest.approx(0.001 * (1 - math.exp(-0.001 / 0.0495)), rel=1e-12)
    # the mean of c (1 - exp(-t/tau)) over the step
    tau = 0.0495
    exact_mean = 0.001 * (1 - tau / 0.001 * (1 - math.exp(-0.001 / tau)))
    assert mean == pytest.approx(exact_mean, rel=1e-9)


def test_fast_path_equals_one_internal_step_at_a_time() -> None:
    rng = np.random.default_rng(3)
    cmds = rng.uniform(-0.5, 0.5, size=(60, 2))  # some saturate, many hit the rate limit
    a = Simulation(SimulationConfig(model="f16-lateral"), seed=0)
    b = Simulation(SimulationConfig(model="f16-lateral"), seed=0)
    for ca, cr in cmds:
        oa = a.step(ca, cr, DT)
        for _ in range(20):
            ob = b.step(ca, cr, 0.001)
    np.testing.assert_allclose(a.state, b.state, rtol=1e-9, atol=1e-12)
    assert oa.roll_rad == pytest.approx(ob.roll_rad, rel=1e-9, abs=1e-12)
    assert a.internal_steps == b.internal_steps == 60 * 20


@pytest.mark.parametrize(
    "config",
    [
        SimulationConfig(),
        SimulationConfig(model="f16-lateral", gain_scale=1.3),
        SimulationConfig(model="f16-lateral", roll_noise_rad=0.01, disturbance=True),
        SimulationConfig(actuators=False, disturbance=True),
        SimulationConfig(max_internal_step_s=0.0007),
    ],
    ids=["thesis-roll", "f16-lateral", "f16-noise-disturbance", "no-actuators", "short-internal-step"],
)
def test_step_computes_the_same_floats_as_before(config: SimulationConfig) -> None:
    rng = np.random.default_rng(8)
    new, old = Simulation(config, seed=3), StepAsBefore(config, seed=3)
    dts = [0.02, 0.0125, 0.001, 0.0005, 0.003, 0.047]
    ca = cr = 0.0
    for k in range(900):
        if rng.random() < 0.3:  # held commands for a while: the linear fast path
            ca, cr = (float(v) for v in rng.uniform(-0.5, 0.5, 2))  # many rate limited or clipped
        # mostly the usual steps, now and then a new length
        dt = dts[int(rng.integers(len(dts)))] if k % 10 else float(rng.uniform(1e-4, 0.05))
        assert new.step(ca, cr, dt) == old.step(ca, cr, dt), k
        assert np.array_equal(new.state, old.state) and new.surfaces_rad == old.surfaces_rad
    assert new.internal_steps == old.internal_steps and new.time_s == old.time_s


def test_step_lengths_beyond_those_kept_compute_the_same_floats() -> None:
    rng = np.random.default_rng(9)
    new, old = Simulation(seed=0), StepAsBefore(seed=0)
    for k in range(300):  # 300 lengths, more than the 256 whose split is kept, each twice
        dt = float(rng.uniform(1e-4, 2e-3))
        for j in range(2):
            ca = 0.3 * math.sin(0.1 * k + j)
            assert new.step(ca, -ca, dt) == old.step(ca, -ca, dt), k
    assert np.array_equal(new.state, old.state)


def test_internal_step_is_at_most_1ms() -> None:
    sim = Simulation(SimulationConfig(), seed=0)
    sim.step(0.0, 0.0, 0.0125)
    assert sim.internal_steps == 13
    sim.step(0.0, 0.0, 0.0005)
    assert sim.internal_steps == 14


def test_same_seed_same_run_and_reset() -> None:
    cfg = SimulationConfig(roll_noise_rad=math.radians(0.5), disturbance=True)

    def run(sim: Simulation) -> list[float]:
        return [sim.step(0.01 * math.sin(0.1 * k), 0.0, DT).roll_measured_rad for k in range(300)]

    a = run(Simulation(cfg, seed=7))
    b = run(Simulation(cfg, seed=7))
    c = run(Simulation(cfg, seed=8))
    assert a == b
    assert a != c
    sim = Simulation(cfg, seed=7)
    first = run(sim)
    sim.reset(seed=7)
    assert sim.time_s == 0.0 and sim.internal_steps == 0
    assert run(sim) == first


def test_noise_statistics() -> None:
    sigma = math.radians(0.5)
    sim = Simulation(SimulationConfig(roll_noise_rad=sigma), seed=1)
    d = np.array(
        [(o.roll_measured_rad - o.roll_rad) for o in (sim.step(0.0, 0.0, DT) for _ in range(20000))]
    )
    # oracle: N(0, sigma^2); the sample std of 20000 draws is within 3 % with overwhelming probability
    assert np.std(d) == pytest.approx(sigma, rel=0.03)
    assert abs(np.mean(d)) < 4 * sigma / math.sqrt(len(d))


def test_disturbance_statistics_independent_of_step() -> None:
    # oracle: N(s) = 0.5/(s+4) driven by white noise of PSD q has variance 0.25 q / 8 [deg^2],
    # and lag-one correlation exp(-4 dt)
    expected_std = 0.5 * math.sqrt(1.0 / 8.0)
    # 600 s is ~1200 correlation times: the sample std is within 6 % at 3 sigma
    for dt in (0.01, 0.05, 0.2):
        sim = Simulation(SimulationConfig(disturbance=True), seed=2)
        n = int(round(600.0 / dt))
        d = np.degrees([sim.step(0.0, 0.0, dt).disturbance_rad for _ in range(n)])
        assert np.std(d) == pytest.approx(expected_std, rel=0.06), dt
        r1 = np.corrcoef(d[:-1], d[1:])[0, 1]
        assert r1 == pytest.approx(math.exp(-4.0 * dt), abs=0.03), dt


def test_disturbance_off_by_default_and_in_roll() -> None:
    sim = Simulation(seed=0)
    assert sim.step(0.0, 0.0, DT).disturbance_rad == 0.0
    sim = Simulation(SimulationConfig(disturbance=True), seed=0)
    obs = sim.step(0.0, 0.0, DT)
    assert obs.roll_rad == obs.disturbance_rad != 0.0  # zero input: roll is the disturbance


def test_strict_with_local_input() -> None:
    sim = Simulation(seed=0)
    with pytest.raises(StepError):
        sim.step(math.nan, 0.0, DT)
    with pytest.raises(StepError):
        sim.step(0.0, math.inf, DT)
    with pytest.raises(StepError):
        sim.step(0.0, 0.0, 0.0)
    with pytest.raises(ConfigError):
        SimulationConfig(roll_noise_rad=-1.0)
    with pytest.raises(ValueError):
        SimulationConfig(model="nope")


def test_step_cost_is_small() -> None:
    # not a wall-clock sleep: a budget check that the precomputed fast path is in use
    sim = Simulation(seed=0)
    sim.step(0.01, 0.0, DT)
    sim.step(0.01, 0.0, DT)
    before = sim.internal_steps
    import time

    t0 = time.perf_counter()
    for k in range(1000):
        sim.step(0.01 * math.sin(0.01 * k), 0.0, DT)
    per_step = (time.perf_counter() - t0) / 1000
    assert sim.internal_steps - before == 20_000
    assert per_step < 1e-3  # 20 internal steps in well under a millisecond
