"""tools.bench_baseline flies what it says (no figure is asserted)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.bench_baseline import exchange_cpu, flight_cpu, lean_pair_cpu, table

ROOT = Path(__file__).resolve().parent.parent


def test_the_exchange_floor_runs_its_round_trips() -> None:
    r = exchange_cpu(200)
    assert r["round_trips"] == 200 and r["asker"] > 0.0 and r["answerer"] >= 0.0


def test_a_flight_of_this_tree_is_measured_and_a_failed_one_said() -> None:
    r = flight_cpu(ROOT, "pi", 1.0)
    assert r["all"] == pytest.approx(r["companion_and_writer"] + r["plant"]) and r["recording_bytes"] > 0
    with pytest.raises(RuntimeError, match="no-such-kind flight failed"):
        flight_cpu(ROOT, "no-such-kind", 1.0)


def test_the_table_names_each_process_and_a_controller_not_flown() -> None:
    run = {"all": 2.0, "companion_and_writer": 1.2, "plant": 0.8}
    res = {"rev": "abc1234", "duration_s": 120.0, "rounds": 2, "load_average_1min_before": 0.5,
           "load_average_1min_after": 0.7, "ff-2dof": {"baseline": {k: 2 * v for k, v in run.items()}, "now": run},
           "plan": {"error": "the plan flight failed"}, "exchange": {"asker": 0.2, "answerer": 0.21, "round_trips": 6000.0}}
    text = "\n".join(table(res))
    assert "ff-2dof     all" in text and "2.00x" in text and "plan        not flown" in text and "6000 datagrams" in text


def test_the_lean_pair_flies_its_step() -> None:
    r = lean_pair_cpu(1000)  # 20 s of ff-2dof on thesis-roll: a 30 deg step, settled
    assert r["round_trips"] == 1000 and r["companion"] > 0.0
    assert abs(r["final_roll_rad"] - 0.5236) < 0.01
