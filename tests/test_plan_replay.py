"""A ``plan`` flight replays offline exactly: the pilot's PWM rounding carry is replayed with it.

``plan`` asks the pilot to carry each tick's PWM rounding to the next (``spreads_rounding``); the
offline replay used to round every tick alone, so a lockstep plan flight (f16-lateral's default)
diverged by one microsecond two ticks after its first step. Real processes over loopback UDP.
"""

from __future__ import annotations

import pytest

from tools.logs.replay import replay_offline
from tools.sitl import build_parser, run_sitl


@pytest.mark.parametrize("model", ["f16-lateral", "thesis-roll"])
def test_a_plan_flight_replays_bit_for_bit(tmp_path, model: str) -> None:
    args = build_parser().parse_args(["--clock", "lockstep", "--model", model, "--controller", "plan",
                                      "--duration", "8", "--no-plot", "--out", str(tmp_path)])
    s = run_sitl(args, log=lambda _m: None)
    assert s["companion_exit"] == 0
    res = replay_offline(str(tmp_path / "flight.mcap"))
    assert res.steps == 400 and res.equal, res.first_divergence
    assert res.attitude_checked == 400 and res.attitude_mismatches == 0


def test_the_step_size_the_flight_tells_plan_is_recorded_and_replayed(tmp_path) -> None:
    # the step's size (the shape of its first ticks) is no --param override: the flight records the
    # parameters it built the controller with, and the replay builds the same
    args = build_parser().parse_args(["--clock", "lockstep", "--duration", "8", "--no-plot", "--amplitude", "10",
                                      "--out", str(tmp_path)])
    s = run_sitl(args, log=lambda _m: None)
    assert s["companion_exit"] == 0
    res = replay_offline(str(tmp_path / "flight.mcap"))
    assert res.params["amplitude_deg"] == 10.0
    assert res.steps == 400 and res.equal, res.first_divergence


@pytest.mark.parametrize("controller", ["plan", "ff-2dof"])
def test_a_flight_with_preview_replays_bit_for_bit(tmp_path, controller: str) -> None:
    # the replay hands the controller the reference ahead of each tick, from the recorded plan, at the
    # tick's recorded time since the engagement, as the pilot did
    plan = tmp_path / "plan.csv"
    plan.write_text("time_s,roll_deg\n0,0\n3,0\n3,15\n6,15\n6,5\n")
    args = build_parser().parse_args(["--clock", "lockstep", "--duration", "8", "--no-plot", "--controller", controller,
                                      "--reference-file", str(plan), "--preview", "5", "--out", str(tmp_path / "run")])
    s = run_sitl(args, log=lambda _m: None)
    assert s["companion_exit"] == 0
    res = replay_offline(str(tmp_path / "run" / "flight.mcap"))
    assert res.params["preview_s"] == 5.0
    assert res.steps == 400 and res.equal, res.first_divergence

