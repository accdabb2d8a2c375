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

from companion import _ff2dof_tables as tables
from companion.ff2dof import FF2DOFParams, build_ff2dof, table_for_preview
from tools.design.causal_limit import limit_pct_at
from tools.design.feedforward import (
    ALL_SPECS,
    TABLE_U_TOL,
    compare_table,
    feedback_margins,
    simulate_ff2dof,
    table_data,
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


@pytest.mark.parametrize("spec", ALL_SPECS, ids=[s.key for s in ALL_SPECS])
def test_shipped_table_is_the_design(spec) -> None:
    # the data file (companion/ff2dof_tables.json, written by `python -m tools design tables --write`)
    # against a fresh solve of the LP, within the solver's tolerances: what `--check` does, per table
    shipped = tables.load()["tables"]
    assert set(shipped) == {s.key for s in ALL_SPECS}
    assert compare_table(spec.key, shipped[spec.key], table_data(spec)) == []
    assert tables.TABLES[spec.key]["u"] == tuple(shipped[spec.key]["u"])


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
