"""The RC and GCS failsafe chain as a companion meets it: sans-I/O timings per firmware, then real
processes whose HEARTBEAT custom_mode goes CIRCLE and RTL; SYS_STATUS of a healthy Plane.

Oracles (ArduPlane sources): ``rc_failsafe_active`` after more than 1 s without a valid frame;
``control_failsafe`` sets ``rc_failsafe`` on the 10th active 50 Hz tick (so 0.18 s after the first
active tick at t = 0); 4.6 enters the short failsafe at once, 4.7 (PR 30350) once the input is more
than FS_SHORT_TIMEOUT old; the long failsafe comes more than FS_LONG_TIMEOUT after the short one
(4.6) or after the last valid input (4.7); the checks are strict ``>`` on a 20 ms tick, hence the
one-tick margins below. Mode numbers: CIRCLE 1, RTL 11.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink)
from plantsim.autopilot import Autopilot, AutopilotConfig
from plantsim.failsafe import FailsafeState, RadioFailsafe, ReceiverWindow
from plantsim.parameters import ParameterStore
from protocol.codec import Codec
from protocol.ids import PlaneMode
from protocol.mavlink import MAVLinkMessage, dialect

from pymavlink import mavutil  # isort: skip

from conftest import free_udp_port  # noqa: E402
from procs import ENV  # noqa: E402

IGN = 65535
TICK = 0.02


def wire(msg: MAVLinkMessage, src: int = 255, comp: int = 191) -> MAVLinkMessage:
    mav = dialect.MAVLink(None, srcSystem=src, srcComponent=comp)
    (frame,) = Codec(1, 1).feed(bytes(msg.pack(mav)))
    assert frame.ok and frame.msg is not None
    return frame.msg


def rc(ail: int = IGN, thr: int = IGN) -> MAVLinkMessage:
    return dialect.MAVLink_rc_channels_override_message(1, 1, ail, IGN, thr, IGN, IGN, IGN, IGN, IGN)


def fly(ap: Autopilot, until_s: float, every: MAVLinkMessage | None = None, src: int = 255) -> list:
    """Advance in 20 ms steps to ``until_s``, sending ``every`` each step; return (t, text) events."""
    texts = []
    while ap.time_s < until_s - 1e-9:
        replies = ap.handle(wire(every, src=src), 0.0).replies if every is not None else []
        out = replies + ap.advance_to(ap.time_us + 20_000, 0.0)
        texts += [(round(ap.time_s, 3), m.text) for m in out if m.get_type() == "STATUSTEXT"]
    return texts


def plane(firmware: str = "4.7", **kw: object) -> Autopilot:
    params = kw.pop("params", ())
    ap = Autopilot(AutopilotConfig(seed=0, firmware=firmware, params=params, **kw))  # type: ignore[arg-type]
    ap.start(0.0)
    return ap


def when(events: list, needle: str) -> float:
    return next(t for t, text in events if needle in text)


@pytest.mark.parametrize("receiver", [True, False])
@pytest.mark.parametrize(
    "windows",
    [(), (ReceiverWindow(0.5, 1.0),), (ReceiverWindow(0.2, 0.3), ReceiverWindow(0.9, None))],
)
def test_receiver_and_simulated_gcs_follow_their_windows(receiver: bool, windows: tuple) -> None:
    # oracle: a source is there when present and no window [start, end) covers the time
    fs = RadioFailsafe("4.7", receiver=receiver, receiver_lost=windows, gcs=receiver, gcs_lost=windows)
    for t_us in range(0, 1_500_000, 10_000):
        there = receiver and not any(w.start_s <= t_us * 1e-6 and (w.end_s is None or t_us * 1e-6 < w.end_s)
                                     for w in windows)
        assert fs.receiver_delivers(t_us) is there, t_us
        before = fs.gcs_last_seen_us
        fs.tick(t_us, PlaneMode.MANUAL, 1500, False, False, ParameterStore())
        assert fs.gcs_last_seen_us == (t_us if there else before), t_us


@pytest.mark.parametrize(
    ("firmware", "short_s", "long_s"),
    [("4.6", 0.18, 0.18 + 5.0), ("4.7", 1.5, 5.0)],
)
def test_no_receiver_chain_timing(firmware: str, short_s: float, long_s: float) -> None:
    ap = plane(firmware, rc_receiver=False)
    ev = fly(ap, 7.0)
    assert when(ev, "Throttle failsafe on") == pytest.approx(0.18, abs=1e-9)
    assert when(ev, "RC Short Failsafe: switched to CIRCLE") == pytest.approx(short_s, abs=TICK + 1e-9)
    assert when(ev, "RC Long Failsafe On: switched to RTL") == pytest.approx(long_s, abs=TICK + 1e-9)
    assert ap.mode == PlaneMode.RTL and ap.failsafe_state == FailsafeState.LONG


def test_overriding_roll_only_without_receiver_meets_failsafe() -> None:
    # the throttle channel reads 0 without a receiver: <= THR_FS_VALUE (950), so no input is valid
    ap = plane("4.7", rc_receiver=False)
    ev = fly(ap, 2.0, every=rc(ail=1700))
    assert "RC Short Failsafe: switched to CIRCLE" in [t for _, t in ev]
    ok = plane("4.7", rc_receiver=False)
    assert fly(ok, 8.0, every=rc(ail=1700, thr=1500)) == []  # throttle overridden: valid input
    assert ok.servo_pwm()[0] == 1700 and ok.mode == PlaneMode.MANUAL


def test_rc_options_ignore_overrides_without_receiver_is_failsafe() -> None:
    ap = plane("4.7", rc_receiver=False, params=(("RC_OPTIONS", 2),))
    ev = fly(ap, 2.0, every=rc(ail=1700, thr=1500))
    assert any("Short Failsafe" in t for _, t in ev)


def test_receiver_lost_while_a_companion_overrides() -> None:
    ap = plane("4.7", rc_lost=(ReceiverWindow(10.0, 20.0),))
    fly(ap, 10.0, every=rc(ail=1700))
    assert ap.servo_pwm()[0] == 1700  # flying on the override
    ev = fly(ap, 12.0, every=rc(ail=1700))
    # the override keeps "new input" coming, but the throttle channel (receiver gone) reads 0
    assert when(ev, "Throttle failsafe on") == pytest.approx(10.18, abs=TICK + 1e-9)
    assert when(ev, "switched to CIRCLE") == pytest.approx(11.5, abs=TICK + 1e-9)
    assert ap.mode == PlaneMode.CIRCLE
    ev = fly(ap, 16.0, every=rc(ail=1700))
    assert when(ev, "RC Long Failsafe On: switched to RTL") == pytest.approx(15.0, abs=TICK + 1e-9)
    assert ap.rc.raw(1) in (0, 1700)  # cleared at the long event, then re-sent by the companion
    ev = fly(ap, 21.0, every=rc(ail=1700))
    assert "RC Long Failsafe Cleared" in [t for _, t in ev]
    assert ap.mode == PlaneMode.RTL  # the long failsafe does not give the mode back


def test_short_failsafe_gives_the_mode_back() -> None:
    ap = plane("4.7", rc_lost=(ReceiverWindow(2.0, 4.0),))
    ev = fly(ap, 6.0)
    texts = [t for _, t in ev]
    assert texts.index("RC Short Failsafe: switched to CIRCLE") < texts.index("RC Short Failsafe Cleared")
    assert ap.mode == PlaneMode.MANUAL
    assert "Long" not in " ".join(texts)


def test_short_action_disabled_still_goes_long() -> None:
    ap = plane("4.7", rc_receiver=False, params=(("FS_SHORT_ACTN", 3),))
    ev = fly(ap, 6.0)
    assert not any("Short" in t for _, t in ev)
    assert when(ev, "RC Long Failsafe On: switched to RTL") == pytest.approx(5.0, abs=TICK + 1e-9)


def test_gcs_failsafe_and_the_companion_that_hides_it() -> None:
    params = (("FS_GCS_ENABL", 1),)
    lost = (ReceiverWindow(1.0),)  # the ground station goes quiet at 1 s, for good
    ap = plane("4.7", params=params, gcs_lost=lost)
    ev = fly(ap, 7.0)
    assert when(ev, "GCS Failsafe On: switched to RTL") == pytest.approx(1.0 + 5.0, abs=TICK + 1e-9)
    assert ap.failsafe_state == FailsafeState.GCS
    # a companion sending HEARTBEAT as the GCS id keeps the failsafe quiet: the trap
    hb = dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    hidden = plane("4.7", params=params, gcs_lost=lost)
    assert fly(hidden, 8.0, every=hb, src=255) == []
    # ... and as another id it does not
    honest = plane("4.7", params=params, gcs_lost=lost)
    assert any("GCS Failsafe On" in t for _, t in fly(honest, 7.0, every=hb, src=42))
    # never seen at all: no GCS failsafe (ArduPlane needs a last-seen time)
    assert fly(plane("4.7", params=params, gcs=False), 8.0) == []


def test_healthy_plane_sys_status_bits() -> None:
    d = dialect
    ap = plane("4.7")
    present, enabled, health = ap.sensor_bits()
    for bit in (d.MAV_SYS_STATUS_GEOFENCE, d.MAV_SYS_STATUS_LOGGING, d.MAV_SYS_STATUS_AHRS,
                d.MAV_SYS_STATUS_SENSOR_3D_GYRO, d.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                d.MAV_SYS_STATUS_SENSOR_RC_RECEIVER, d.MAV_SYS_STATUS_PREARM_CHECK):  # fmt: skip
        assert health & bit, hex(bit)
    assert not present & d.MAV_SYS_STATUS_GEOFENCE  # no fence, but not breached
    assert present & enabled & d.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    assert not enabled & d.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION  # MANUAL
    # every present-and-enabled sensor is healthy
    assert present & enabled & ~health == 0
    lost = plane("4.7", rc_receiver=False, params=(("THR_FAILSAFE", 1),))
    fly(lost, 2.0, every=rc(ail=1500))
    assert not lost.sensor_bits()[2] & d.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    assert lost.mode == PlaneMode.CIRCLE
    p, e, h = lost.sensor_bits()
    assert e & h & d.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL  # CIRCLE navigates


# -- real processes ---------------------------------------------------------------------------------
def _modes(conn: mavutil.mavfile, seconds: float) -> list[tuple[float, int]]:
    """(wall time since start, custom_mode) at each change of the plant's HEARTBEAT mode."""
    t0 = time.monotonic()
    out: list[tuple[float, int]] = []
    while time.monotonic() - t0 < seconds:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if m is None or m.get_srcSystem() != 1:
            continue
        if not out or out[-1][1] != m.custom_mode:
            out.append((time.monotonic() - t0, m.custom_mode))
    return out


def test_no_receiver_process_reports_circle_then_rtl() -> None:
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=42)  # not the GCS
    p = subprocess.Popen(
        [sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
         "--no-rc-receiver", "--param", "FS_LONG_TIMEOUT=3", "--max-time", "20", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    try:
        first = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=20)  # sent at t = 0
        assert first is not None and first.custom_mode == PlaneMode.MANUAL
        modes = _modes(conn, 5.0)
        print(f"\nno receiver, 4.7, FS_LONG_TIMEOUT=3: HEARTBEAT custom_mode (s, mode) {modes}")
        changes = [(t, m) for t, m in modes if m != PlaneMode.MANUAL]
        assert [m for _, m in changes] == [PlaneMode.CIRCLE, PlaneMode.RTL], modes
        # the HEARTBEAT goes out at the mode change: CIRCLE at 1.5 s, RTL at 3 s of plant time
        assert changes[0][0] == pytest.approx(1.5, abs=0.4)
        assert changes[1][0] == pytest.approx(3.0, abs=0.4)
    finally:
        p.terminate()
        p.wait(10)
        conn.close()
