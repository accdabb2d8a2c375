"""RC_CHANNELS from the plant's simulated receiver, and ``--rc-channel N=PWM@T`` moving a channel.

Oracles: ArduPilot's RC_CHANNELS reports what each channel reads (``RC_Channel::get_radio_in``:
the override while one is in force, else the receiver), 0 with no receiver; the receiver's sticks
sit at RCn_TRIM (1500) unless moved.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from procs import ENV  # noqa: E402

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink)
from plantsim.actuator import AILERON
from plantsim.autopilot import Autopilot, AutopilotConfig
from plantsim.cli import build_parser, config_from_args
from plantsim.failsafe import StickChange
from protocol.codec import Codec
from protocol.mavlink import dialect

IGN = 65535


def _wire(msg, src=255):
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(dialect.MAVLink(None, srcSystem=src, srcComponent=191))))
    return frame.msg


def _rc_channels(ap: Autopilot, until_s: float) -> list:
    out = []
    while ap.time_s < until_s - 1e-9:
        out += [m for m in ap.advance_to(ap.time_us + 20_000, 0.0) if m.get_type() == "RC_CHANNELS"]
    return out


def test_streamed_at_4_hz_with_sticks_at_trim() -> None:
    ap = Autopilot(AutopilotConfig(seed=0))
    ap.start(0.0)
    msgs = _rc_channels(ap, 2.0)
    assert len(msgs) == 8  # 4 Hz for 2 s (t = 0 went out with start)
    m = msgs[-1]
    assert m.chancount == 16 and [getattr(m, f"chan{i}_raw") for i in range(1, 17)] == [1500] * 16


def test_schedule_moves_a_channel_and_overrides_show() -> None:
    ap = Autopilot(AutopilotConfig(seed=0, rc_schedule=(StickChange(7, 1900, 1.0), StickChange(7, 1100, 2.0))))
    ap.start(0.0)
    assert ap.rc_channels().chan7_raw == 1500
    _rc_channels(ap, 1.0)
    assert ap.rc_channels().chan7_raw == 1900
    ap.handle(_wire(dialect.MAVLink_rc_channels_override_message(1, 1, 1700, *[IGN] * 7)), 0.0)
    m = ap.rc_channels()
    assert (m.chan1_raw, m.chan7_raw) == (1700, 1900)  # the override is what channel 1 reads
    _rc_channels(ap, 2.0)
    assert ap.rc_channels().chan7_raw == 1100


def test_scheduled_roll_stick_moves_the_aileron_in_manual() -> None:
    ap = Autopilot(AutopilotConfig(seed=0, rc_schedule=(StickChange(1, 1900, 0.0),)))
    ap.start(0.0)
    _rc_channels(ap, 0.5)
    # RC1 1900 is full stick: the aileron command is the 21.5 deg limit (Table 2.1.2)
    assert ap.surface_commands_rad[0] == pytest.approx(AILERON.limit_rad)
    assert AILERON.limit_rad == pytest.approx(math.radians(21.5))


def test_no_receiver_reports_zero() -> None:
    ap = Autopilot(AutopilotConfig(seed=0, rc_receiver=False))
    ap.start(0.0)
    m = ap.rc_channels()
    assert m.chancount == 0 and m.chan7_raw == 0


@pytest.mark.parametrize("bad", ["7", "7=1900@x", "0=1900@1", "7=3000@1", "7=1900@-1"])
def test_bad_rc_channel_is_exit_2_naming_the_option(bad: str) -> None:
    r = subprocess.run([sys.executable, "-m", "plantsim.cli", "--rc-channel", bad, "--max-time", "0.1"],
                       capture_output=True, text=True, env=ENV, timeout=30)
    assert r.returncode == 2 and "--rc-channel" in r.stderr and "Traceback" not in r.stderr


def test_cli_builds_the_schedule_in_time_order() -> None:
    args = build_parser().parse_args(["--rc-channel", "7=1100@6", "--rc-channel", "7=1900@2", "--rc-channel", "8=1000"])
    cfg = config_from_args(args)
    assert [(c.channel, c.pwm, c.time_s) for c in cfg.rc_schedule] == [(8, 1000, 0.0), (7, 1900, 2.0), (7, 1100, 6.0)]
