"""Every change of the reference judged as its own step, and verdicts that say what happened.

Oracles: closed forms on synthetic control arrays (a first-order lag 1 - exp(-t/tau) enters the 2 %
band at tau ln 50 after each change; a lag cut short by the next change has not settled), the
shipped limit table of thesis-roll, and real flights for the three wrong verdicts of issue 20: a PI
flight that ran out of time, a dry run, and a design flown on a plant that is not its model.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import free_udp_port
from procs import companion, plant

from tools.design.causal_limit import limit_pct_at
from tools.logs.legs import Plant, against_limit, legs_of
from tools.logs.metrics import Engagement, Verdict, step_metrics

DT = 0.02
TAU = 2.0


def _lag_flight(changes: list[tuple[float, float]], t_end: float) -> dict[str, np.ndarray]:
    """Control arrays of a first-order lag (tau 2 s) following a staircase of (time [s], level [rad])."""
    t = np.arange(0.0, t_end, DT)
    r = np.zeros_like(t)
    y = np.zeros_like(t)
    for tc, lvl in changes:
        r[t >= tc - 1e-9] = lvl
    for k in range(1, t.size):  # exact discretisation of y' = (r - y) / tau with r held over a sample
        y[k] = r[k - 1] + (y[k - 1] - r[k - 1]) * math.exp(-DT / TAU)
    return {"t_s": t, "reference_rad": r, "roll_rad": y, "aileron_deg": np.degrees(r - y)}


def _legs(c: dict[str, np.ndarray], completed: bool = True, preview_s: float = 0.0) -> list[dict]:
    n = c["t_s"].size
    return legs_of(c, [Engagement(0, 0, n, "ENGAGED -> STOPPED on STOP (duration reached)", completed)], preview_s)


def test_each_change_is_its_own_step_with_its_closed_form_settling() -> None:
    c = _lag_flight([(1.0, 0.2), (30.0, 0.4), (32.0, 0.1)], 60.0)
    legs = _legs(c)
    assert [(round(g["from_deg"], 2), round(g["to_deg"], 2)) for g in legs] == [
        (0.0, round(math.degrees(0.2), 2)), (round(math.degrees(0.2), 2), round(math.degrees(0.4), 2)),
        (round(math.degrees(0.4), 2), round(math.degrees(0.1), 2))]
    first, second, third = legs
    # the first leg: from rest, tracked, the lag's closed-form settling time from its own change
    assert first["from_rest"] and first["true_roll"]["verdict"] == Verdict.TRACKED.value
    assert first["true_roll"]["settling_time_s"] == pytest.approx(TAU * math.log(50), abs=0.03)
    assert first["undershoot_pct"] == pytest.approx(0.0, abs=1e-9)
    # the second: from rest (28 s later), cut short by the third 2 s on: not settled, and it says why
    assert second["from_rest"]
    m = second["true_roll"]
    assert m["verdict"] == Verdict.NOT_SETTLED.value and m["settling_time_s"] is None
    assert m["verdict_detail"].startswith("did not settle before the next change of the reference")
    # the third starts while the roll still moves: not from rest, so no "x the limit"
    assert not third["from_rest"] and "still moving" in third["rest"]
    assert third["true_roll"]["verdict"] == Verdict.TRACKED.value
    assert third["true_roll"]["settling_time_s"] > 0
    lim = against_limit(third, Plant("thesis-roll"))
    assert math.isnan(lim["x_the_limit"]) and "not from rest" in lim["text"]


def test_x_the_limit_only_against_a_known_plant_with_a_linear_model() -> None:
    c = _lag_flight([(1.0, math.radians(30.0))], 40.0)
    (leg,) = _legs(c)
    ts = leg["true_roll"]["settling_time_s"]
    known = against_limit(leg, Plant("thesis-roll"))
    assert known["kind"] == "undershoot"
    assert known["limit_pct"] == pytest.approx(limit_pct_at(ts))  # the shipped table: a 30 deg step from rest
    assert known["x_the_limit"] == pytest.approx(0.0)  # a lag never undershoots
    assert "x the limit" in known["text"] and "on thesis-roll" in known["text"]
    # the recording's design model is not the plant flown: no figure quoted against it
    design = against_limit(leg, Plant("thesis-roll", known=False))
    assert math.isnan(design["x_the_limit"]) and "design model" in design["text"]
    # a plant without a linear model (the JSBSim C172) has no limit, and the entry says so
    c172 = against_limit(leg, Plant("jsbsim:c172p"))
    assert math.isnan(c172["x_the_limit"]) and "no linear model" in c172["text"]
    assert "0.00 x" not in design["text"] + c172["text"]


def test_a_ramp_is_a_leg_from_its_start_to_the_next_change() -> None:
    t_end = 40.0
    c = _lag_flight([], t_end)
    t = c["t_s"]
    r = np.clip((t - 5.0) / 5.0, 0.0, 1.0) * 0.3  # 0 until 5 s, a ramp to 0.3 rad by 10 s, then held
    y = np.zeros_like(t)
    for k in range(1, t.size):
        y[k] = r[k - 1] + (y[k - 1] - r[k - 1]) * math.exp(-DT / TAU)
    c.update(reference_rad=r, roll_rad=y)
    (leg,) = _legs(c)
    assert leg["kind"] == "ramp" and leg["t_change_s"] == pytest.approx(5.0, abs=1.5 * DT)
    assert leg["t_level_s"] == pytest.approx(10.0, abs=1.5 * DT)
    assert leg["size_deg"] == pytest.approx(math.degrees(0.3))
    assert leg["true_roll"]["verdict"] == Verdict.TRACKED.value


def test_a_corner_between_two_slopes_starts_another_leg() -> None:
    # a plan 0 -> 15 deg over 1 s, then on to 30 deg by 6 s: two ramps, two legs, each of its own size
    c = _lag_flight([], 40.0)
    t = c["t_s"]
    r = np.radians(np.interp(t, [0.0, 1.0, 6.0], [0.0, 15.0, 30.0]))
    y = np.zeros_like(t)
    for k in range(1, t.size):
        y[k] = r[k - 1] + (y[k - 1] - r[k - 1]) * math.exp(-DT / TAU)
    c.update(reference_rad=r, roll_rad=y)
    first, second = _legs(c)
    assert first["kind"] == second["kind"] == "ramp"
    assert (first["from_deg"], first["to_deg"]) == pytest.approx((0.0, 15.0), abs=1e-6)
    assert (second["from_deg"], second["to_deg"]) == pytest.approx((15.0, 30.0), abs=1e-6)
    assert second["t_change_s"] == pytest.approx(1.0, abs=1.5 * DT)
    assert second["t_level_s"] == pytest.approx(6.0, abs=1.5 * DT)
    # the second starts while the roll still follows the first: not from rest, so no "x the limit"
    assert not second["from_rest"]
    assert second["true_roll"]["verdict"] == Verdict.TRACKED.value


def test_a_step_released_at_its_change_is_released_early_not_no_step() -> None:
    from tools.logs.legs import format_legs

    c = _lag_flight([(1.0, 0.2), (30.0, -0.2)], 30.04)  # the engagement ends 2 samples after the reversal
    n = c["t_s"].size
    legs = legs_of(c, [Engagement(0, 0, n, "ENGAGED -> PROTECTED on BREACH", False)])
    m = legs[1]["true_roll"]
    assert m["verdict"] == Verdict.RELEASED_EARLY.value and m["settling_time_s"] is None
    assert m["verdict_detail"] == ("the engagement ended 2 samples after the change (ENGAGED -> PROTECTED on BREACH): "
                                   "too little of the step to judge")
    legs[1]["limit"] = against_limit(legs[1], Plant("thesis-roll"))
    text = "\n".join(format_legs(legs))
    assert "released early" in text and "no settling time" not in text  # the verdict says why, once


def test_a_leg_that_did_not_settle_shows_no_final_value_only_its_last() -> None:
    from tools.logs.legs import format_legs

    legs = _legs(_lag_flight([(1.0, 0.2), (30.0, 0.4), (32.0, 0.1)], 60.0))
    rows = format_legs(legs)
    second = next(r for r in rows if r.split()[:1] == ["2"])
    assert "did not settle" in second and second.split()[-1] == "-"  # no "final" for a response still moving
    assert any(r.strip().startswith("leg 2: did not settle before the next change") and "last value" in r for r in rows)
    first = next(r for r in rows if r.split()[:1] == ["1"])
    assert first.split()[-1] == f"{legs[0]['true_roll']['final_value']:.4f}"


def test_a_dry_run_has_no_step_figures() -> None:
    c = _lag_flight([(1.0, 0.2)], 10.0)
    c["roll_rad"] = np.zeros_like(c["t_s"])  # nothing was sent: the roll never moved
    c["dry_run"] = np.ones(c["t_s"].size, bool)
    (leg,) = _legs(c)
    assert leg["true_roll"]["verdict"] == Verdict.NOT_FLOWN.value
    assert leg["true_roll"]["settling_time_s"] is None and "dry run" in leg["true_roll"]["verdict_detail"]


def test_creeping_toward_the_reference_is_not_a_steady_state_error() -> None:
    t = np.arange(0.0, 19.0, DT)
    creeping = 1.0 - np.exp(-t / 7.0)  # 93 % of the way after 19 s, still moving 1 %/s
    m = step_metrics(t, creeping, 1.0)
    assert m["verdict"] == Verdict.NOT_SETTLED.value
    assert m["verdict_detail"].startswith("did not settle within the flight: still moving toward the reference")
    assert "steady-state error" not in m["verdict_detail"]
    flat = 0.93 * (1.0 - np.exp(-t / 1.0))  # at 0.93 and flat: a real steady-state error
    m = step_metrics(t, flat, 1.0)
    assert m["verdict"] == Verdict.OFF_REFERENCE.value and "steady-state error 7.0 %" in m["verdict_detail"]


def test_a_dip_cut_short_by_the_next_change_did_not_settle_it_did_not_diverge() -> None:
    # a non-minimum-phase start: the roll goes the wrong way, 1.3 steps deep 2 s on, when a square
    # wave's next edge comes: not enough of the response to call it a divergence
    t = np.arange(0.0, 2.0, DT)
    dip = -1.3 * np.sin(0.5 * math.pi * t / 2.0)
    cut = step_metrics(t, dip, 1.0, window_end="before the next change of the reference", interrupted=True)
    assert cut["verdict"] == Verdict.NOT_SETTLED.value
    assert cut["verdict_detail"].startswith("did not settle before the next change of the reference: still moving "
                                            "away from the reference")
    # the same run-away to the end of the flight is one
    assert step_metrics(t, dip, 1.0)["verdict"] == Verdict.DIVERGED.value


# -- real flights: the wrong verdicts of issue 20 -------------------------------------------------
def test_pi_out_of_time_did_not_settle_on_the_wire(tmp_path) -> None:
    """``sitl --controller pi --gain-scale 0.9 --duration 20``: was "settled at 0.9291 ...: steady-state error 7.1 %"."""
    args = ["--controller", "pi", "--gain-scale", "0.9", "--duration", "20", "--no-plot", "--out", str(tmp_path / "r")]
    p = subprocess.run([sys.executable, "-m", "tools", "sitl", *args], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "did not settle within the flight" in p.stdout.lower(), p.stdout
    assert "steady-state error" not in p.stdout
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["step"]["true_roll"]["verdict"] == Verdict.NOT_SETTLED.value
    assert s["legs"][0]["true_roll"]["verdict"] == Verdict.NOT_SETTLED.value
    assert "no settling time" in s["legs"][0]["limit"]["text"]


def test_dry_run_reports_not_flown(tmp_path) -> None:
    """A dry run was "settled ... the wrong way: steady-state error 100 %"."""
    from tools.logs.analyze import analyze_flight, format_markdown

    port = free_udp_port()
    rec = tmp_path / "dry.mcap"
    comp = companion(port, "--clock", "realtime", "--controller", "pi", "--duration", "3", "--dry-run",
                     "--record", str(rec))
    time.sleep(0.3)
    pl = plant(port, "--clock", "realtime")
    try:
        assert comp.wait(30) == 0, "\n".join(comp.lines)
    finally:
        comp.stop()
        pl.stop()
    report, _series = analyze_flight(str(rec))
    (leg,) = report["legs"]
    assert leg["true_roll"]["verdict"] == Verdict.NOT_FLOWN.value
    steps = [s for s in report["segments"] if s["kind"] == "step"]
    assert steps and all(s["step"]["true_roll"]["verdict"] == Verdict.NOT_FLOWN.value for s in steps)
    text = format_markdown(report)
    assert "steady-state error" not in text and "not flown" in text


def test_design_flown_on_another_plant_is_not_put_beside_its_limit(tmp_path) -> None:
    """The thesis design flown on the JSBSim C172 read "0.00 x the limit" against thesis-roll's limit."""
    pytest.importorskip("jsbsim")
    port = free_udp_port()
    rec = tmp_path / "c172.mcap"
    comp = companion(port, "--clock", "lockstep", "--model", "thesis-roll", "--controller", "pi",
                     "--amplitude", "10", "--duration", "15", "--record", str(rec))
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--model", "jsbsim:c172p", "--quiet")
    try:
        assert comp.wait(120) == 0, "\n".join(comp.lines)
    finally:
        comp.stop()
        pl.stop()
    for extra, why in (([], "design model"), (["--plant", "jsbsim:c172p"], "no linear model")):
        p = subprocess.run([sys.executable, "-m", "tools", "analyze", str(rec), "--quiet", *extra],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        assert "x the limit (" not in p.stdout and "0.00 x" not in p.stdout, p.stdout
        assert why in p.stdout, p.stdout
    bad = subprocess.run([sys.executable, "-m", "tools", "analyze", str(rec), "--plant", "no-such-model"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--plant" in bad.stderr and "Traceback" not in bad.stderr


def test_a_staircase_plan_is_judged_leg_by_leg_on_the_wire(tmp_path) -> None:
    """``sitl --reference-file``: each step of the plan with its own size, settling and limit; no
    "step" block computed from the plan's first sample off 0."""
    plan = tmp_path / "stairs.csv"
    plan.write_text("time_s,roll_deg\n0,0\n2,0\n2,15\n22,15\n22,30\n")
    args = ["--controller", "pi-ffc-2dof", "--reference-file", str(plan), "--duration", "45", "--no-plot",
            "--out", str(tmp_path / "r")]
    p = subprocess.run([sys.executable, "-m", "tools", "sitl", *args], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "legs: each change of the plan on its own (2;" in p.stdout and "step at t" not in p.stdout, p.stdout
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    first, second = s["legs"]
    assert [round(g["size_deg"], 6) for g in s["legs"]] == [15.0, 15.0]
    assert first["t_change_s"] == pytest.approx(2.0, abs=DT) and second["t_change_s"] == pytest.approx(22.0, abs=DT)
    for g in (first, second):  # each settled before the next change and is put beside its own limit
        assert g["true_roll"]["verdict"] == Verdict.TRACKED.value and g["from_rest"]
        assert g["limit"]["kind"] == "undershoot" and "on thesis-roll" in g["limit"]["text"]
        ts = g["true_roll"]["settling_time_s"]
        assert g["limit"]["x_the_limit"] == pytest.approx(g["undershoot_pct"] / g["limit"]["limit_pct"])
        assert f"at {ts:.1f} s" in g["limit"]["text"]
    # tools analyze of the same recording: a plan, the same two legs beside the same limits
    a = subprocess.run([sys.executable, "-m", "tools", "analyze", s["mcap"], "--quiet", "--plant", "thesis-roll"],
                       capture_output=True, text=True, timeout=120)
    assert a.returncode == 0, a.stderr
    assert "a planned reference (5 points, up to 30 deg)" in a.stdout and "reference step" not in a.stdout
    for g in (first, second):
        assert g["limit"]["text"] in a.stdout, a.stdout


def test_campaign_row_table_and_plot_say_did_not_settle(tmp_path, capsys) -> None:
    """The same PI flight out of time in a campaign: its row, its table and its plot say "did not settle"."""
    from tools.campaign.cli import main as campaign_main
    from tools.campaign.results import read_csv

    spec = tmp_path / "c.toml"
    spec.write_text('controller = "pi"\nduration_s = 20\ngain_scale = 0.9\n')
    out = tmp_path / "out"
    assert campaign_main([str(spec), "--out", str(out), "--workers", "1"]) == 0
    (row,) = read_csv(out / "results.csv")
    assert row["verdict"] == Verdict.NOT_SETTLED.value and row["settling_s"] == "nan"
    text = capsys.readouterr().out
    lines = text.splitlines()
    head, line = next((s, lines[i + 1]) for i, s in enumerate(lines) if s.strip().startswith("controller"))
    cols = dict(zip(head.split()[:5], line.split()[:5], strict=True))  # controller runs ok tracked unsettled
    assert cols["tracked"] == "0" and cols["unsettled"] == "1", text
    assert "steady-state error" not in text
    assert (out / "settling_vs_undershoot.png").stat().st_size > 0
