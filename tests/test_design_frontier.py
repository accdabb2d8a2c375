"""The frontier search: its vectorised evaluation against python-control, its invariants, the shipped design."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from tools.design.analysis import loop_margins, step_metrics
from tools.design.compensators import pi_ffc_controller_tfs
from tools.design.frontier import (
    FRONTIER_THESIS_ROLL,
    FeasibilityLimits,
    Structure,
    feedback_margins,
    pareto_mask,
    search_frontier,
    select_balanced,
    true_roll_step_stats,
)
from tools.design.limits import undershoot_bound
from tools.design.models import roll_tf
from tools.design.twodof import TwoDOFParams, two_dof_true_roll

THESIS_PI_TRUE = (18.14, 35.86)  # docs/design.md section 4: settling [s], undershoot [%] (python-control)
STEP_TOL = 0.03


@pytest.fixture(scope="module")
def g() -> ct.TransferFunction:
    return roll_tf("thesis-roll")


@pytest.fixture(scope="module")
def small_search(g: ct.TransferFunction):
    return search_frontier(g, n_initial=200, n_rounds=2, n_children=4, max_parents=20, seed=1)


DESIGNS = np.array([
    [0.223, 0.0143, 0.0, 0.0, 0.0, 1.0],
    [0.5, 0.034, 0.5, 0.0, 0.0, 1.0],
    [0.499, 0.0339, 0.651, 3.37, 2.58, 0.694],
    [0.25, 0.016, 0.0, 1.3, 2.8, 1.0],
])


def test_vectorised_evaluation_matches_python_control(g: ct.TransferFunction) -> None:
    m, sound = feedback_margins(DESIGNS[:, 0], DESIGNS[:, 1], DESIGNS[:, 2], g)
    assert sound.all()
    for gain in (1.0, 1.05):
        s = true_roll_step_stats(DESIGNS, g, plant_gain=gain)
        for i, row in enumerate(DESIGNS):
            info = step_metrics(two_dof_true_roll(TwoDOFParams(*row), g, plant_gain=gain), np.linspace(0, 150, 7501))
            assert s.settling_time_s[i] == pytest.approx(info["SettlingTime"], abs=0.08)
            assert s.undershoot_pct[i] == pytest.approx(info["Undershoot"], abs=0.05)
    for i, row in enumerate(DESIGNS):
        k, _ = pi_ffc_controller_tfs(row[0], row[1], g, row[2])
        ref = loop_margins(k * g)
        assert m.phase_margin_deg[i] == pytest.approx(ref.phase_margin_deg, abs=0.05)
        assert m.gain_margin_db[i] == pytest.approx(ref.gain_margin_db, abs=0.01)
        assert m.delay_margin_s[i] == pytest.approx(ref.delay_margin_s, rel=5e-3)


def test_pareto_and_selection() -> None:
    ts = np.array([10.0, 12.0, 11.0, 15.0, np.inf, 12.0])
    us = np.array([50.0, 20.0, 30.0, 10.0, 0.0, 25.0])
    np.testing.assert_array_equal(pareto_mask(ts, us), [True, True, True, True, False, False])
    # balanced: min(1 - ts/18, 1 - us/36) is largest for (12, 20): min(0.333, 0.444)
    assert select_balanced(ts, us, (18.0, 36.0)) == 1
    assert select_balanced(np.array([20.0]), np.array([10.0]), (18.0, 36.0)) is None


def test_small_search_invariants(small_search, g: ct.TransferFunction) -> None:
    r = small_search
    lim = FeasibilityLimits()
    assert set(r.fronts) == {s.value for s in Structure}
    assert all(len(f) > 0 for f in r.fronts.values())
    f = r.front
    assert np.all(np.diff(f.settling_time_s) >= 0) and np.all(np.diff(f.undershoot_pct) < 0), "non-dominated"
    assert np.all(f.phase_margin_deg >= lim.min_phase_margin_deg)
    assert np.all(f.gain_margin_db >= lim.min_gain_margin_db)
    assert np.all(f.delay_margin_s >= lim.min_delay_margin_s)
    assert np.all(f.worst_settling_time_s <= lim.max_settling_ratio * f.settling_time_s + 1e-9)
    # every design lies above the RHP-zero bound (docs/design.md section 4)
    assert np.all(f.undershoot_pct / 100 >= undershoot_bound(f.settling_time_s, 0.2497))
    # the reference, evaluated on the search grid, is the thesis PI's true-roll point
    assert r.reference[0] == pytest.approx(THESIS_PI_TRUE[0], abs=0.08)
    assert r.reference[1] == pytest.approx(THESIS_PI_TRUE[1], abs=0.05)
    if r.selected is not None:  # a search this small may not find one; the full one does
        assert f.settling_time_s[r.selected] < r.reference[0] and f.undershoot_pct[r.selected] < r.reference[1]


def test_search_is_deterministic(small_search, g: ct.TransferFunction) -> None:
    again = search_frontier(g, n_initial=200, n_rounds=2, n_children=4, max_parents=20, seed=1)
    np.testing.assert_array_equal(again.front.params, small_search.front.params)
    np.testing.assert_array_equal(again.front.settling_time_s, small_search.front.settling_time_s)


def test_shipped_frontier_design_beats_the_thesis_pi(g: ct.TransferFunction) -> None:
    # FRONTIER_THESIS_ROLL (tools.design.frontier): python-control on the continuous loop
    # gives true-roll settling 15.4 s and undershoot 30.6 % against the thesis PI's 18.14 s and
    # 35.86 % (docs/design.md section 4), with PM 61.7 deg, GM 7.37 dB, delay margin 0.88 s.
    p = FRONTIER_THESIS_ROLL
    info = step_metrics(two_dof_true_roll(p, g), np.linspace(0, 150, 7501))
    assert info["SettlingTime"] < THESIS_PI_TRUE[0] and info["Undershoot"] < THESIS_PI_TRUE[1]
    assert info["SettlingTime"] == pytest.approx(15.4, rel=STEP_TOL)
    assert info["Undershoot"] == pytest.approx(30.6, rel=STEP_TOL)
    assert info["SteadyStateValue"] == pytest.approx(1.0)
    k, _ = pi_ffc_controller_tfs(p.kp, p.ki, g, p.beta)
    m = loop_margins(k * g)
    assert m.phase_margin_deg >= 45.0 and m.gain_margin_db >= 6.0 and m.delay_margin_s >= 0.5
    assert m.phase_margin_deg == pytest.approx(61.7, abs=0.1)
    assert m.gain_margin_db == pytest.approx(7.37, abs=0.01)
    assert m.delay_margin_s == pytest.approx(0.88, abs=0.01)
    assert p.ki / p.kp == pytest.approx(0.06798, rel=0.01), "PI zero on the plant's slow pole"
    # The robustness the search asked for: within 1.25 x nominal under +-2.5 % plant gain.
    for gain in (0.975, 1.025):
        ts = step_metrics(two_dof_true_roll(p, g, plant_gain=gain), np.linspace(0, 150, 7501))["SettlingTime"]
        assert ts <= 1.25 * info["SettlingTime"]
