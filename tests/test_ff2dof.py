"""``ff-2dof`` offline: the shipped tables, the discrete loop at 50 Hz against the limit, robustness, margins, limits.

Oracles: the causal limit (tools.design.causal_limit, tested against Middleton's bound and
issue 11's figures), issue 11's targets (settling <= 15 s, undershoot <= 2x the limit; with
the plant's gain 10 % off: stable, settled within 25 s, final within 2 %, undershoot <= 1.5x
nominal + 1 point; PM >= 45 deg, GM >= 6 dB, delay margin >= 0.5 s), and properties
(the prediction equals the roll on the exact model; the aileron never leaves its limit).
"""

from __future__ import annotations

import math
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from lp_tolerance import HIGHS_FEASIBILITY_TOL, output_tolerance

from companion import _ff2dof_tables as tables
from companion.ff2dof import FF2DOFParams, build_ff2dof, table_for_preview
from protocol.sampling import zoh
from tools.design.causal_limit import LimitProblem, limit_pct_at, plant_with_actuator
from tools.design.feedforward import (
    ALL_SPECS,
    TABLE_DT_S,
    TABLE_U_TOL,
    compare_table,
    design_feedforward,
    feedback_margins,
    simulate_ff2dof,
    tables_text,
)

DT = 0.02
AMP = math.radians(30.0)
LIMIT = math.radians(21.5)


def _step(t: float) -> float:
    return AMP if t >= 1.0 else 0.0


def _info(sim: dict[str, np.ndarray], t0: float = 1.0, amp: float = AMP) -> dict[str, float]:
    k0 = int(round(t0 / DT))
    yn = sim["y"][k0:] / amp
    i = ct.step_info(yn, T=sim["t"][k0:] - t0, SettlingTimeThreshold=0.02)
    return {"settling": float(i["SettlingTime"]), "undershoot": float(i["Undershoot"]), "final": float(np.mean(yn[-50:]))}


@pytest.fixture(scope="module")
def nominal() -> dict[str, float]:
    sim = simulate_ff2dof(build_ff2dof(FF2DOFParams(), DT), 50.0, _step)
    return {**_info(sim), "u_max": float(np.max(np.abs(sim["u"]))), "pred_err": float(np.max(np.abs(sim["y_ff"] - sim["y"])))}


def _table_figures(spec, u: np.ndarray) -> dict[str, float]:
    """What a feed-forward table is for, from the table alone: the roll it gives on the LP's own
    model (the ZOH plant behind the lag, re-simulated here), how far it leaves the settling band and
    the limits, the aileron it ends on, and the LP's objective on it."""
    p = LimitProblem(amplitude_deg=spec.amplitude_deg, dt_s=TABLE_DT_S, horizon_s=spec.horizon_s,
                     preview_s=spec.preview_s)
    a, b, c = plant_with_actuator(p.num, p.den, p.time_constant_s)
    ad, bd = zoh(a, b, p.dt_s)
    x = np.zeros(ad.shape[0])
    y = np.empty(u.size + 1)
    surface = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k], surface[k] = c[0] @ x, x[-1]
        x = ad @ x + bd[:, 0] * uk
    y[-1] = c[0] @ x
    t = (np.arange(u.size + 1) - int(round(p.preview_s / p.dt_s))) * p.dt_s
    after = t >= spec.settling_time_s - 1e-9
    undershoot = max(0.0, float(-y.min()))
    return {
        "undershoot": undershoot,
        "band_excess": float(np.max(np.abs(y[after] - 1.0)) - p.band),
        "limit_excess": float(np.max(np.abs(u)) - p.aileron_limit_deg / spec.amplitude_deg),
        "rate_excess": float(np.max(np.abs(u - surface)) - p.rate_limit_deg_s * p.time_constant_s / spec.amplitude_deg),
        "final_u_error": float(u[-1] * p.dc_gain - 1.0),
        "objective": undershoot + spec.smoothness * float(np.sum(np.abs(np.diff(np.r_[0.0, u]))))
        + spec.tracking_weight * p.dt_s * float(np.sum(np.abs(y[after] - 1.0))),
        "y_tol": output_tolerance(ad, c),
        "after": int(after.sum()),
    }


@pytest.mark.parametrize("spec", ALL_SPECS, ids=[s.key for s in ALL_SPECS])
def test_shipped_table_is_the_design(spec) -> None:
    # The data file (companion/ff2dof_tables.json, written by `python -m tools design tables --write`
    # on one machine) against the LP solved here, compared by what a table is for, never entry by
    # entry: the LP's optimum is unique only up to HiGHS's tolerances (tests/lp_tolerance.py), and
    # its flat directions let two CPUs return tables ~3e-6 apart that are equally optimal.
    data = tables.load()
    assert set(data["tables"]) == {s.key for s in ALL_SPECS}
    assert data["table_dt_s"] == TABLE_DT_S
    tab = data["tables"][spec.key]
    assert tables.TABLES[spec.key]["u"] == tuple(tab["u"])
    # the spec it was solved for is the spec of today's design (exact: these are inputs)
    for k in ("settling_time_s", "preview_s", "smoothness", "tracking_weight", "amplitude_deg"):
        assert tab[k] == getattr(spec, k), (spec.key, k)
    sol = design_feedforward(spec)
    shipped = _table_figures(spec, np.asarray(tab["u"], float))
    here = _table_figures(spec, sol.u)
    tol_y, tol = shipped["y_tol"], HIGHS_FEASIBILITY_TOL
    # the file rounds u to 1e-9 per entry (far inside tol) and the LP's undershoot to 1e-4 points
    assert shipped["undershoot"] == pytest.approx(here["undershoot"], abs=tol_y), spec.key
    assert tab["lp_undershoot_pct"] == pytest.approx(100 * sol.undershoot, abs=100 * tol_y + 5e-5), spec.key
    # the constraints it was designed to meet: settled in the band, within the aileron's
    # travel and rate (the surface rate model), ending on the aileron that holds the step
    assert shipped["band_excess"] <= tol_y, spec.key
    assert shipped["limit_excess"] <= tol, spec.key
    assert shipped["rate_excess"] <= tol_y, spec.key
    assert abs(shipped["final_u_error"]) <= tol, spec.key
    # as good as the optimum found here: each term of the objective is off by at most its
    # share of the tolerances (the undershoot and each tracked sample by tol_y, each of the
    # total variation's 2 n changes by tol)
    tol_j = tol_y * (1.0 + spec.tracking_weight * TABLE_DT_S * shipped["after"]) + spec.smoothness * 2 * len(tab["u"]) * tol
    assert shipped["objective"] == pytest.approx(here["objective"], abs=tol_j), spec.key


def test_a_changed_table_is_found() -> None:
    shipped = tables.load()["tables"]["causal"]
    fresh = {**shipped, "u": list(shipped["u"])}
    fresh["u"][100] += 2 * TABLE_U_TOL
    fresh["settling_time_s"] = 13.0
    bad = compare_table("causal", shipped, fresh)
    assert len(bad) == 2 and "u[100]" in bad[1] and "settling_time_s" in bad[0]


def test_the_tables_command_checks_a_table_and_reports_a_difference(tmp_path, monkeypatch) -> None:
    from tools.report import tables as command

    assert command.main(["--check", "--table", "preview_30s"]) == 0
    data = tables.load()
    data["tables"]["preview_30s"]["u"][5] += 1e-3
    edited = tmp_path / "t.json"
    edited.write_text(tables_text(data))
    monkeypatch.setattr(command, "DATA_PATH", edited)
    assert command.main(["--check", "--table", "preview_30s"]) == 1


def test_nominal_step_near_the_limit(nominal) -> None:
    assert nominal["settling"] <= 15.0
    ratio = nominal["undershoot"] / limit_pct_at(nominal["settling"])
    assert ratio <= 1.3, ratio  # moonshot (issue 11): <= 1.3x the limit at its own settling time
    assert nominal["final"] == pytest.approx(1.0, abs=0.005)
    assert nominal["u_max"] <= LIMIT


def test_prediction_is_the_roll_on_the_exact_model(nominal) -> None:
    # the feedback sees y_ff - y = 0 when the model is exact: the feed-forward alone flies
    assert nominal["pred_err"] < 1e-9


@pytest.mark.parametrize("gain", [0.9, 1.1])
def test_plant_gain_off_by_ten_percent(nominal, gain: float) -> None:
    sim = simulate_ff2dof(build_ff2dof(FF2DOFParams(), DT), 60.0, _step, plant_gain=gain)
    i = _info(sim)
    assert i["settling"] <= 25.0
    assert i["final"] == pytest.approx(1.0, abs=0.02)
    assert i["undershoot"] <= 1.5 * nominal["undershoot"] + 1.0
    assert np.max(np.abs(sim["u"])) <= LIMIT


def test_feedback_margins() -> None:
    m = feedback_margins(FF2DOFParams(), DT)
    assert m["phase_margin_deg"] >= 45.0
    assert m["gain_margin_db"] >= 6.0
    assert m["delay_margin_s"] >= 0.5
    assert m["closed_loop_max_pole_abs"] < 1.0


def test_overlapping_changes_keep_the_aileron_within_its_limit() -> None:
    # +45 deg, then -45 deg 3 s later, then 0 at 6 s: the copies of the feed-forward overlap
    def ref(t: float) -> float:
        return 0.0 if t < 1.0 else (math.radians(45.0) if t < 4.0 else (-math.radians(45.0) if t < 7.0 else 0.0))

    ctl = build_ff2dof(FF2DOFParams(), DT)
    sim = simulate_ff2dof(ctl, 60.0, ref, plant_gain=1.1)
    assert np.max(np.abs(sim["u"])) <= LIMIT + 1e-12
    assert np.max(np.abs(sim["u_ff"])) <= LIMIT + 1e-12
    # and it comes back: the last 10 s within 2 % of the 45 deg swing
    assert np.max(np.abs(sim["y"][-500:])) < 0.02 * math.radians(45.0)


def test_outputs_are_plain_floats() -> None:
    # the recorder writes JSON: numpy scalars have no place in a step's outputs
    ctl = build_ff2dof(FF2DOFParams(), DT)
    for k in range(200):
        s = ctl.step(AMP if k > 10 else 0.0, 0.001 * k)
        assert all(type(v) is float for v in (s.u_rad, s.u_unsat_rad, s.error_rad, *s.terms.values()))


def test_bumpless_reset_and_non_finite_input() -> None:
    ctl = build_ff2dof(FF2DOFParams(), DT)
    ctl.reset(0.05, y0_rad=0.1)
    s = ctl.step(0.1, 0.1)
    assert s.u_rad == pytest.approx(0.05)
    held = ctl.step(math.nan, 0.1)
    assert held.terms["held"] == 1.0 and held.u_rad == s.u_rad
    assert np.isfinite(ctl.state).all()


def test_preview_tables_and_pre_action() -> None:
    assert table_for_preview(0.0)[0] == "causal"
    assert table_for_preview(3.0)[0] == "causal"
    assert table_for_preview(20.0)[0] == "preview_20s"
    assert table_for_preview(25.0)[0] == "preview_20s"
    ctl = build_ff2dof(FF2DOFParams(preview_s=20.0), DT)
    assert ctl.lead_s == 20.0

    def plan(t: float) -> float:
        return AMP if t >= 30.0 else 0.0

    sim = simulate_ff2dof(ctl, 60.0, plan)
    k30 = int(round(30.0 / DT))
    assert np.max(np.abs(sim["u"][:k30])) > math.radians(0.5), "the aileron moves before the planned time"
    i = _info(sim, t0=30.0)
    assert i["undershoot"] <= 1.0 and i["settling"] <= 8.0
    assert -np.min(sim["y"]) / AMP <= 0.01
    assert np.max(np.abs(sim["u"])) <= LIMIT


def test_flight_module_needs_no_python_control() -> None:
    code = ("import sys, companion.ff2dof as f; f.build_ff2dof(f.FF2DOFParams(), 0.02); "
            "print('control' in sys.modules, 'matplotlib' in sys.modules, 'scipy.optimize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False", "False"]


def test_registry_entry_and_its_model() -> None:
    from companion.controller import ControllerKind, ControllerSpec, build_controller
    from protocol.errors import ConfigError

    c = build_controller(ControllerSpec(ControllerKind.FF_2DOF, params={"preview_s": 10.0}), DT)
    assert c.lead_s == 10.0 and c.describe()["table"] == "preview_10s"
    with pytest.raises(ConfigError, match="thesis-roll only"):
        ControllerSpec(ControllerKind.FF_2DOF, model="f16-lateral")
    with pytest.raises(ConfigError, match="preview_s"):
        ControllerSpec(ControllerKind.FF_2DOF, params={"preview_s": -1.0})


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 333.0, 1000.0])
def test_fir_by_table_values_equals_the_direct_fir(rate_hz):
    """Oracle: the same controller with the direct 1-per-tap FIR; equal to rounding (1e-12 rad)
    over steps, a ramp, random changes and a hold longer than the window."""
    import random

    fast = build_ff2dof(FF2DOFParams(), 1.0 / rate_hz)
    direct = build_ff2dof(FF2DOFParams(), 1.0 / rate_hz)
    assert fast._blocks
    direct._blocks = False
    fast._sparse = direct._sparse = False  # the two window products (the sparse sum: the test below)
    rng = random.Random(int(rate_hz))
    r = 0.0
    n = min(fast._n_taps + 2000, 25000)
    for i in range(n):
        if rng.random() < 0.002:
            r = rng.uniform(-0.7, 0.7)
        if 1000 < i < 1500:
            r += 1e-4
        y = 0.3 * math.sin(i * 0.001)
        a, b = fast.step(r, y), direct.step(r, y)
        assert abs(a.u_rad - b.u_rad) <= 1e-12 and abs(a.terms["u_ff"] - b.terms["u_ff"]) <= 1e-12, i
    assert np.allclose(fast.state, direct.state, rtol=0, atol=1e-12)


@pytest.mark.parametrize("rate_hz", [10.0, 50.0, 1000.0])
@pytest.mark.parametrize("shape", ["step", "staircase", "ramp_then_steps", "busy_then_quiet", "random"])
def test_the_sum_over_a_few_changes_equals_the_window_product(rate_hz, shape):
    """Oracle: the same controller with its window product only (``_sparse`` off: the FIR flown
    before). Equal to rounding (1e-12 rad) on references that keep the sum of changes (a step, a
    staircase), that switch it to the window (a ramp, then steps) and back once the window empties (a
    busy stretch, then a hold longer than the window) and random ones; at 10 Hz the window is one
    tap per table value."""
    import random

    dt = 1.0 / rate_hz
    fast, window = build_ff2dof(FF2DOFParams(), dt), build_ff2dof(FF2DOFParams(), dt)
    window._sparse = False
    n_win = fast._n_taps
    n = min(int(2.2 * n_win) + 200, 40000)
    rng = random.Random(int(rate_hz) + len(shape))
    r = 0.0
    dense_seen = sparse_seen = 0
    for i in range(n):
        t = i * dt
        if shape == "step":
            r = 0.5 if t >= 1.0 else 0.0
        elif shape == "staircase":
            r = 0.1 * int(t // 7.0)
        elif shape == "ramp_then_steps":
            r = min(t, 10.0) * 0.03 if t < 10.0 else 0.3 + 0.2 * ((int(t) // 5) % 2)
        elif shape == "busy_then_quiet":
            r = 0.4 * math.sin(2.0 * t) if t < 5.0 else 0.1
        elif rng.random() < 0.004:
            r = rng.uniform(-0.7, 0.7)
        y = 0.3 * math.sin(i * 0.001)
        a, b = fast.step(r, y), window.step(r, y)
        assert abs(a.u_rad - b.u_rad) <= 1e-12 and abs(a.terms["u_ff"] - b.terms["u_ff"]) <= 1e-12, (shape, i)
        dense_seen += fast._dense
        sparse_seen += not fast._dense
    assert np.allclose(fast.state, window.state, rtol=0, atol=1e-12)
    if shape in ("step", "staircase"):
        assert dense_seen == 0
    if shape in ("ramp_then_steps", "busy_then_quiet"):
        assert dense_seen > 0
        if shape == "busy_then_quiet" and n > n_win + int(6.0 / dt):  # the window emptied: the sum again
            assert not fast._dense and sparse_seen > n - n_win - int(6.0 / dt)
    fast.reset(0.1)
    window.reset(0.1)
    for i in range(300):  # after a reset both start again from nothing
        a, b = fast.step(0.2, 0.0), window.step(0.2, 0.0)
        assert abs(a.u_rad - b.u_rad) <= 1e-12, i
