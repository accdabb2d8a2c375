"""End to end: ff-2dof (the default before plan) against the limit on the wire, robust, and with a planned manoeuvre.

Real processes (plantsim and the companion over loopback UDP, lockstep), the MCAP read back. The
oracle is the causal limit (tools.design.causal_limit, tested against Middleton's bound) and
issue 11's targets: 2 % settling <= 15 s and TRUE-roll undershoot <= 2x the limit at its own
settling time; with the plant's gain 10 % off, stable, settled within 25 s, final within 2 %,
undershoot <= 1.5x nominal + 1 point; a planned step (preview) undershoots <= 1 % of the step
over the whole flight and settles within 8 s of the planned time.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tools.design.causal_limit import limit_pct_at
from tools.logs.columns import read_flight
from tools.logs.metrics import control_arrays, step_metrics

STEP_DEG = 30.0
LIMIT_DEG = 21.5


def _sitl(out: Path, duration: float, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "tools", "sitl", "--duration", f"{duration:g}", "--amplitude", f"{STEP_DEG:g}",
           "--no-plot", "--json", "--out", str(out), "--timeout", "240", "--controller", "ff-2dof", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def nominal(tmp_path_factory) -> dict:
    return _sitl(tmp_path_factory.mktemp("ff2dof"), 40.0)


def test_ff_2dof_meets_the_wire_targets(nominal) -> None:
    assert nominal["controller"] == "ff-2dof"
    m = nominal["step"]["true_roll"]
    assert m["settling_time_s"] <= 15.0
    ratio = m["undershoot_pct"] / limit_pct_at(m["settling_time_s"])
    assert ratio <= 2.0, ratio
    assert nominal["step"]["against_limit"]["x_the_limit"] == pytest.approx(ratio)
    assert m["final_value"] == pytest.approx(1.0, abs=0.01)
    assert nominal["step"]["aileron_max_abs_deg"] <= LIMIT_DEG
    # the MCAP read back holds the TRUE roll from ATTITUDE and the controller's own terms
    c = control_arrays(read_flight(nominal["mcap"]))
    assert {"terms.u_ff", "terms.y_ff", "terms.e_fb"} <= set(c)
    for key in ("aileron_rad", "terms.u_ff", "terms.y_ff"):  # plain numbers in the JSON records
        col = np.asarray(c[key], float)
        assert col.ndim == 1 and np.all(np.isfinite(col)), key
    assert np.max(np.abs(c["aileron_rad"])) <= math.radians(LIMIT_DEG)
    assert np.all(np.isnan(c["augmented_rad"])), "no augmented signal passed off as the roll"


@pytest.mark.parametrize("gain", [0.9, 1.1])
def test_plant_gain_off_by_ten_percent(nominal, tmp_path_factory, gain: float) -> None:
    s = _sitl(tmp_path_factory.mktemp(f"gain{gain}"), 40.0, "--gain-scale", f"{gain:g}")
    m = s["step"]["true_roll"]
    assert s["plant"]["gain_scale"] == gain
    assert m["settling_time_s"] <= 25.0
    assert m["final_value"] == pytest.approx(1.0, abs=0.02)
    assert m["undershoot_pct"] <= 1.5 * nominal["step"]["true_roll"]["undershoot_pct"] + 1.0
    assert s["step"]["aileron_max_abs_deg"] <= LIMIT_DEG


def test_planned_step_with_preview(tmp_path: Path) -> None:
    plan = tmp_path / "plan.csv"
    plan.write_text("time_s,roll_deg\n0,0\n30,0\n30,30\n")
    s = _sitl(tmp_path / "run", 45.0, "--reference-file", str(plan), "--preview", "20")
    c = control_arrays(read_flight(s["mcap"]))
    t, y = c["t_s"], np.degrees(c["roll_rad"])
    ail = np.asarray(c["aileron_deg"], float)
    before = t < 30.0
    assert np.max(np.abs(ail[before])) > 1.0, "the aileron pre-acts before the planned time"
    assert -np.min(y) <= 0.01 * STEP_DEG, "TRUE roll undershoot over the whole flight <= 1 % of the step"
    after = t >= 30.0
    m = step_metrics(t[after], np.radians(y[after]), math.radians(STEP_DEG))
    assert m["settling_time_s"] <= 8.0
    assert np.max(np.abs(ail)) <= LIMIT_DEG


def test_malformed_plan_is_refused_with_option_and_line(tmp_path: Path) -> None:
    plan = tmp_path / "bad.csv"
    plan.write_text("time_s,roll_deg\n0,0\n20,10\n10,5\n")
    p = subprocess.run([sys.executable, "-m", "companion.cli", "--reference-file", str(plan), "--duration", "1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "--reference-file" in p.stderr and "line 4" in p.stderr and "Traceback" not in p.stderr
