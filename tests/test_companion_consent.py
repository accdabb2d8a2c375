"""Engage switch and ground station watch (sans-I/O), and the two outputs' messages.

Oracles: RC_CHANNELS/MANUAL_CONTROL field meanings (MAVLink common.xml); ArduPlane's MANUAL_CONTROL
mapping RCn_MIN + (RCn_MAX - RCn_MIN)(y + 1000)/2000 truncated (the plant implements it:
plantsim.rc.manual_control_pwm, used here as the independent side).
"""

from __future__ import annotations

import pytest

from companion.config import OutputKind
from companion.consent import EngageSwitch, GcsWatch
from companion.output import INT16_MAX, command_message, manual_control_y, release_message
from plantsim.rc import MANUAL_CONTROL_AXES, manual_control_pwm
from protocol.codec import Codec
from protocol.mavlink import dialect as d
from protocol.pwm import RcChannelMap


def _rc(ch7, count=16):
    chans = [1500] * 18
    chans[6] = ch7
    return d.MAVLink_rc_channels_message(0, count, *chans, 255)


def test_switch_high_only_above_threshold_and_fresh():
    sw = EngageSwitch(7, 1800, stale_s=0.5)
    assert "no RC_CHANNELS" in sw.why_not(0.0)
    sw.on_rc_channels(_rc(1900), 0.0)
    assert sw.high(0.1)
    assert "older than" in sw.why_not(0.6)
    sw.on_rc_channels(_rc(1800), 1.0)
    assert not sw.high(1.0) and "1800 us" in sw.why_not(1.0)
    for nothing in (0, 65535):
        sw.on_rc_channels(_rc(nothing), 2.0)
        assert "no value" in sw.why_not(2.0)
    sw.on_rc_channels(_rc(1900, count=6), 3.0)  # beyond chancount
    assert not sw.high(3.0)


def _hb(src, comp, typ):
    a, b = Codec(src, comp), Codec(1, 1)
    return b.feed(a.encode(d.MAVLink_heartbeat_message(typ, d.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)))[0].msg


def test_gcs_watch():
    w = GcsWatch(timeout_s=2.0, own=(255, 191))
    assert w.why_not(0.0) is None  # nothing seen: not blocking unless required
    assert GcsWatch(2.0, (255, 191), require=True).why_not(0.0) == "no ground station heartbeat yet"
    assert not w.on_heartbeat(_hb(255, 191, d.MAV_TYPE_GCS), 0.0)  # our own frame
    assert not w.on_heartbeat(_hb(1, 1, d.MAV_TYPE_FIXED_WING), 0.0)  # not a GCS
    assert w.on_heartbeat(_hb(255, 190, d.MAV_TYPE_GCS), 0.0)  # same sysid, the GCS's component
    assert not w.lost(1.9) and w.lost(2.1) and "2.1 s" in w.why_not(2.1)
    assert w.on_heartbeat(_hb(255, 190, d.MAV_TYPE_GCS), 3.0) and w.why_not(3.0) is None


@pytest.mark.parametrize("rc", [RcChannelMap(), RcChannelMap(1000, 1520, 2000, True), RcChannelMap(982, 1494, 2006)])
def test_manual_control_y_gives_exactly_the_pwm(rc):
    off, scale, rev = MANUAL_CONTROL_AXES["y"]
    for pwm in range(rc.min_pwm, rc.max_pwm + 1):
        y = manual_control_y(pwm, rc)
        assert -1000 <= y <= 1000
        assert manual_control_pwm(y, off, scale, rev, rc.min_pwm, rc.max_pwm) == pwm, (pwm, y)


def test_messages_of_each_output():
    rc = RcChannelMap()
    m = command_message(OutputKind.RC_OVERRIDE, 1, 1, 2, rc, 1600)
    assert m.get_type() == "RC_CHANNELS_OVERRIDE" and m.chan2_raw == 1600 and m.chan1_raw == 65535
    assert release_message(OutputKind.RC_OVERRIDE, 1, 1, 2).chan2_raw == 0
    assert release_message(OutputKind.RC_OVERRIDE, 1, 1, 10).chan10_raw == 65534
    m = command_message(OutputKind.MANUAL_CONTROL, 1, 1, 1, rc, 1900)
    assert m.get_type() == "MANUAL_CONTROL" and m.target == 1 and m.y == 1000
    assert (m.x, m.z, m.r) == (INT16_MAX,) * 3
    assert release_message(OutputKind.MANUAL_CONTROL, 1, 1, 1).y == INT16_MAX
