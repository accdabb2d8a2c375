"""tools.bench_plantsim's in-process tick benchmark: it flies what it says (no figure is asserted)."""

from __future__ import annotations

import json

import pytest

from tools.bench_plantsim import bench_tick, main


def test_bench_tick_flies_its_ticks() -> None:
    r = bench_tick(ticks=100, period_s=0.02, rounds=2)
    assert r["ticks"] == 100 and r["sim_s"] == pytest.approx(2.0)
    assert len(r["rounds_us_per_tick"]) == 2 and r["cpu_us_per_tick"] > 0.0


def test_bench_tick_from_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tick", "--ticks", "20", "--rounds", "1", "--period", "0.01"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["mode"] == "tick" and r["sim_s"] == pytest.approx(0.2)
    with pytest.raises(SystemExit):
        main(["tick", "--ticks", "0"])
