"""A lockstep flight is the same flight however late the companion answers.

The plant sends its ATTITUDE again after ``--resend-after`` of wall-clock silence, for a frame lost
either way. An answer later than that (``plan`` solving at a change of its preview, a loaded
machine) crosses the copy on the link. The companion used to answer every copy it read, with the
same command; that second answer reached the plant after its next ATTITUDE, and the plant, which
cannot tell two equal overrides apart, stepped on it: the aircraft flew on past a sample the
controller never saw. A CI run under load saw 399 controller steps where 400 were flown.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.pilot import copy_is_news
from tools.logs.columns import read_columns
from tools.logs.replay import replay_offline
from tools.sitl import build_parser, run_sitl

MS = 1_000_000


def test_a_prompt_answer_lost_is_sent_again_on_the_first_copy() -> None:
    # the sample came at 0, we answered at 0.2 ms, the copy comes 500 ms later: the answer was lost
    assert copy_is_news(int(0.2 * MS), 0, 500 * MS)
    # and lost again: the copy we answered came at 500, our answer at 500.2, the next copy at 1000
    assert copy_is_news(int(500.2 * MS), 500 * MS, 1000 * MS)


def test_copies_read_after_a_late_answer_crossed_it() -> None:
    # a 290 ms solve: the sample came at 0, copies at 50, 100, ... waited; answered at 290, read at 290.1
    for _ in range(5):  # every copy read in that one batch
        assert not copy_is_news(290 * MS, 0, int(290.1 * MS))
    # one still on its way when we answered late (the plant sent it as our answer left)
    assert not copy_is_news(49 * MS, 0, 51 * MS)
    # a late answer lost: the copies go on coming, and the one about as late again after it is news
    assert not copy_is_news(290 * MS, 0, 550 * MS)
    assert copy_is_news(290 * MS, 0, 600 * MS)


def test_a_copy_before_any_answer_is_news() -> None:
    assert copy_is_news(None, 0, 5 * MS)


_PLAN = "time_s,roll_deg\n0,0\n3,0\n3,15\n6,15\n6,5\n"


def _fly(out: Path, plan: Path, plant_extra: list[str]) -> tuple[dict, dict[str, np.ndarray]]:
    args = build_parser().parse_args(["--clock", "lockstep", "--duration", "8", "--no-plot", "--controller", "plan",
                                      "--reference-file", str(plan), "--preview", "5", "--out", str(out)])
    args.plant_extra = plant_extra
    s = run_sitl(args, log=lambda _m: None)
    assert s["companion_exit"] == 0
    flight = read_columns(str(out / "flight.mcap"), decode=["companion/control"], topic_filter=["companion/control"])
    ctl = flight.topic("companion/control")
    assert ctl is not None
    return s, ctl.columns


def test_resends_and_a_jittered_link_skip_no_sample(tmp_path) -> None:
    # the plant resends after 50 ms, so plan's slower preview solves are crossed by copies; the 0-4 ms
    # of delay each way lets an answer to a copy arrive after the plant stepped (the previous code
    # skipped 8 to 27 samples of 400 in four of four such flights). The rule mistakes a crossed copy
    # for news only when the delays to read the sample and the copy, and twice the plant's delay to
    # read our answer, add up to more than the 50 ms (here at most 16 ms, 34 ms left for a loaded
    # machine's stalls). The flight must be the one flown on a perfect link: every sample stepped
    # once, no tick missing, every command the same.
    plan = tmp_path / "plan.csv"
    plan.write_text(_PLAN)
    s, cols = _fly(tmp_path / "jittered", plan, ["--resend-after", "0.05", "--link-delay-ms", "2",
                                                 "--link-jitter-ms", "2"])
    pilot = s["companion"]["pilot"]
    print(f"\nATTITUDE copies read {pilot['attitude_repeats']}, crossed a late answer {pilot['attitude_crossed']}, "
          f"late {pilot['attitude_late']}, held ticks {pilot['held_ticks']}")
    stepped = cols["stepped"].astype(bool)
    tb = cols["attitude_time_boot_ms"][stepped]
    assert stepped.sum() == 400 and np.all(np.diff(tb) == 20), [(int(tb[i]), int(tb[i + 1])) for i in
                                                                np.nonzero(np.diff(tb) != 20)[0]]
    res = replay_offline(str(tmp_path / "jittered" / "flight.mcap"))
    assert res.steps == 400 and res.equal and res.tick_gaps == 0, res.first_divergence

    _, ref = _fly(tmp_path / "perfect", plan, [])
    ref_stepped = ref["stepped"].astype(bool)
    for key in ("attitude_time_boot_ms", "roll_rad", "aileron_rad", "aileron_pwm"):
        assert np.array_equal(cols[key][stepped], ref[key][ref_stepped]), key
