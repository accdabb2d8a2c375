"""The two-degree-of-freedom controller kind ``pi-ffc-2dof``: defaults, validation, discrete loop, two inputs."""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest

from companion.controller import (
    ControllerKind,
    ControllerSpec,
    build_controller,
    closed_form,
    default_params,
    simulate_discrete_loop,
)
from protocol.errors import ConfigError
from tools.design.frontier import FRONTIER_THESIS_ROLL
from tools.design.models import roll_tf
from tools.design.realise import zoh_plant
from tools.design.twodof import TwoInputRealisation, two_dof_true_roll

KIND = ControllerKind.PI_FFC_2DOF
DT = 0.02
LIMIT = math.radians(21.5)
THESIS_PI_TRUE = (18.14, 35.86)  # docs/design.md section 4: true-roll settling [s], undershoot [%]
STEP_TOL = 0.03


@pytest.fixture(scope="module")
def plant_d() -> tuple[np.ndarray, ...]:
    return zoh_plant(roll_tf("thesis-roll"), DT)


def test_defaults_are_the_frontier_design() -> None:
    assert KIND.value == "pi-ffc-2dof"
    assert default_params(KIND) == FRONTIER_THESIS_ROLL.as_dict()
    f16 = default_params(KIND, "f16-lateral")
    assert f16["tz"] == 0.0 and f16["tp"] == 0.0, "minimum-phase model: no pre-filter"
    assert f16["kp"] < 0


def test_spec_validation() -> None:
    for key, bad in [("tp", -1.0), ("tz", -0.1), ("zeta", 0.0), ("beta", 1.5)]:
        with pytest.raises(ConfigError) as e:
            ControllerSpec(KIND, params={key: bad})
        assert e.value.option == key
    with pytest.raises(ConfigError, match="tz"):
        ControllerSpec(KIND, params={"tp": 0.0, "tz": 1.0})  # improper pre-filter
    with pytest.raises(ConfigError, match="allowed"):
        ControllerSpec(KIND, params={"L": 1.0})
    assert ControllerSpec(KIND, params={"tp": 0.0, "tz": 0.0}).effective_params()["tp"] == 0.0


def test_closed_form_gives_the_two_dof_reference_response() -> None:
    g = roll_tf("thesis-roll")
    outs, den = closed_form(ControllerSpec(KIND))
    k = ct.tf(outs["u"], den)
    t = ct.feedback(g, k) * (k + ct.tf(outs["u_r"], den))
    w = np.geomspace(1e-3, 10, 200)
    np.testing.assert_allclose(np.asarray(t(1j * w)).ravel(),
                               np.asarray(two_dof_true_roll(FRONTIER_THESIS_ROLL, g)(1j * w)).ravel(), rtol=1e-6)


def test_sampled_loop_beats_thesis_pi_on_true_roll(plant_d: tuple[np.ndarray, ...]) -> None:
    # 50 Hz Tustin controller + ZOH plant, 30 deg step: the continuous figures (15.4 s, 30.6 %,
    # tools.design.frontier) within the time-grid tolerance, and better than the thesis
    # PI's 18.14 s / 35.86 % on both counts.
    amp = math.radians(30.0)
    c = build_controller(ControllerSpec(KIND), DT)
    n = int(round(150.0 / DT)) + 1
    t = np.arange(n) * DT
    sim = simulate_discrete_loop(c, plant_d, np.full(n, amp))
    y = sim["y"] / amp
    info = ct.step_info(y, T=t, yfinal=1.0)
    assert info["SettlingTime"] == pytest.approx(15.4, rel=STEP_TOL)
    assert info["Undershoot"] == pytest.approx(30.6, rel=STEP_TOL)
    assert info["SettlingTime"] < THESIS_PI_TRUE[0] and info["Undershoot"] < THESIS_PI_TRUE[1]
    assert y[-1] == pytest.approx(1.0, abs=1e-4), "integral action on the true error"
    assert np.max(np.abs(sim["u"])) < LIMIT, "30 deg step: no saturation"
    # the continuous loop, as in test_controller.py
    y_c = ct.step_response(two_dof_true_roll(FRONTIER_THESIS_ROLL, roll_tf("thesis-roll")), T=t).outputs.ravel()
    assert np.max(np.abs(y - y_c)) < 5e-3


def test_two_inputs_in_describe_and_terms() -> None:
    c = build_controller(ControllerSpec(KIND), DT)
    assert isinstance(c.realisation, TwoInputRealisation)
    d = json.loads(json.dumps(c.describe()))
    n = len(d["A"])
    assert n == 2 + 5, "pre-filter (2) + pi-ffc on thesis-roll (5)"
    assert all(len(row) == 2 for row in d["B"]) and all(len(row) == 2 for row in d["D"])
    assert len(d["C"]) == 2 and d["input"].startswith("[r_rad, y_rad]")
    assert len(d["x_reference_per_rad"]) == n
    s = c.step(0.1, 0.0)
    assert set(s.terms) == {"w", "e_aug", "r_f", "p", "i", "saturated", "held"}
    assert s.error_rad == pytest.approx(0.1)
    # r_f starts at the measured roll (0) and moves off slowly: F is strictly proper
    assert abs(s.terms["r_f"]) < 1e-3
    assert s.terms["p"] == pytest.approx(c.params["kp"] * s.terms["e_aug"])
    assert s.augmented_rad == pytest.approx(0.0 + s.terms["w"])


def test_prefilter_starts_on_the_measured_roll() -> None:
    # Engaged while banked at 10 deg with the reference there too: nothing moves, whatever
    # the pre-filter's state at reset (lazy start on the first measured roll, or explicit y0).
    y0 = math.radians(10.0)
    u0 = math.radians(2.0)
    for explicit in (False, True):
        c = build_controller(ControllerSpec(KIND), DT)
        c.reset(u0, y0 if explicit else None)
        for _ in range(400):
            s = c.step(y0, y0)
            assert s.u_rad == pytest.approx(u0, abs=1e-12)
            assert s.terms["r_f"] == pytest.approx(y0, abs=1e-12)
    # A reference step from the engaged attitude goes through the pre-filter, not around it.
    c = build_controller(ControllerSpec(KIND), DT)
    c.reset(0.0)
    first = c.step(y0 + 0.1, y0)
    assert first.terms["r_f"] == pytest.approx(y0, abs=1e-3)


def test_non_finite_first_sample_keeps_the_start_pending() -> None:
    a = build_controller(ControllerSpec(KIND), DT)
    b = build_controller(ControllerSpec(KIND), DT)
    a.reset(0.0)
    b.reset(0.0)
    held = a.step(0.2, math.nan)
    assert held.terms["held"] == 1.0 and held.u_rad == 0.0
    assert a.step(0.2, 0.05) == b.step(0.2, 0.05), "as if the bad sample never came"


def test_no_prefilter_is_pi_ffc(plant_d: tuple[np.ndarray, ...]) -> None:
    amp = math.radians(5.0)
    n = 3000
    r = np.full(n, amp)
    params = {"kp": 0.5, "ki": 0.034, "beta": 0.5, "tz": 0.0, "tp": 0.0, "zeta": 1.0}
    two = simulate_discrete_loop(build_controller(ControllerSpec(KIND, params=params), DT), plant_d, r)
    one = simulate_discrete_loop(build_controller(ControllerSpec(ControllerKind.PI_FFC), DT), plant_d, r)
    np.testing.assert_allclose(two["y"], one["y"], atol=1e-12)
    np.testing.assert_allclose(two["u"], one["u"], atol=1e-12)
