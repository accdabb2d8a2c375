"""plantsim on a serial device: a pseudo-terminal pair (``os.openpty``), reached through a symlink outside
/dev, with pymavlink framing on the other end, in real time; the device pulled and plugged back.

The plant opens the pty's slave by a symlink path (as a udev /dev/serial/by-id/... link would be);
the test is the companion on the master side, packing and parsing with pymavlink's MAVLink object.
Figures are printed (``pytest -s``); the assertions are behaviour with wide margins.
"""

from __future__ import annotations

import os
import select
import statistics
import sys
import time
from pathlib import Path

from procs import Proc  # noqa: E402

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink)
from protocol.mavlink import MAVLinkMessage, dialect

IGN = 65535


class PtyPeer:
    """The companion's end of a pty pair: raw bytes on the master fd, framed by pymavlink."""

    def __init__(self, link: Path) -> None:
        self.master, self.slave = os.openpty()
        os.set_blocking(self.master, False)
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(os.ttyname(self.slave))
        self.mav = dialect.MAVLink(None, srcSystem=255, srcComponent=191)
        self.log: list[tuple[float, MAVLinkMessage]] = []

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            r, _, _ = select.select([self.master], [], [], min(0.02, left))
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            now = time.monotonic()
            for m in self.mav.parse_buffer(data) or []:
                self.log.append((now, m))

    def send(self, msg: MAVLinkMessage) -> None:
        os.write(self.master, msg.pack(self.mav))

    def of(self, name: str, since: float = 0.0) -> list[tuple[float, MAVLinkMessage]]:
        return [(t, m) for t, m in self.log if m.get_type() == name and t >= since]

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def _override(aileron: int) -> MAVLinkMessage:
    # throttle (channel 3) too, as a companion without a receiver must (see test_plantsim_failsafe)
    return dialect.MAVLink_rc_channels_override_message(
        1, 1, aileron, IGN, IGN, IGN, IGN, IGN, IGN, IGN
    )


def test_pty_flight_in_real_time(tmp_path: Path) -> None:
    link = tmp_path / "autopilot"  # a path outside /dev, like a udev symlink
    peer = PtyPeer(link)
    plant = Proc(
        [sys.executable, "-m", "plantsim.cli", "--connect", f"{link},57600", "--max-time", "30"]
    )
    try:
        plant.wait_line("plantsim: thesis-roll, realtime", timeout_s=20)
        t_ready = time.monotonic()
        peer.pump(3.0)
        hbs = peer.of("HEARTBEAT")
        assert hbs, "no HEARTBEAT over the pty"
        att = peer.of("ATTITUDE")
        t0, t1 = att[0][0], att[-1][0]
        rate = (len(att) - 1) / (t1 - t0)
        gaps_ms = sorted(1e3 * (b[0] - a[0]) for a, b in zip(att, att[1:], strict=False))
        p99 = gaps_ms[int(0.99 * (len(gaps_ms) - 1))]
        assert hbs[0][0] - t_ready < 0.5  # said at start, not a second later
        print(
            f"\npty 57600: ATTITUDE {rate:.1f} Hz, gap p50 {statistics.median(gaps_ms):.1f} ms "
            f"p99 {p99:.1f} ms"
        )
        assert 40.0 < rate < 60.0  # 50 Hz stream
        t_cmd = time.monotonic()
        for _ in range(40):  # 2 s of overrides at 20 Hz
            peer.send(_override(1700))
            peer.pump(0.05)
        servo = [(t, m.servo1_raw) for t, m in peer.of("SERVO_OUTPUT_RAW", since=t_cmd)]
        reached = [t for t, v in servo if v == 1700]
        assert reached, f"servo1 never reached 1700: {servo[-5:]}"
        print(f"pty 57600: override 1700 -> SERVO_OUTPUT_RAW 1700 after {1e3 * (reached[0] - t_cmd):.0f} ms")
        assert reached[0] - t_cmd < 1.5
        plant.stop()
        assert not any("Traceback" in line for line in plant.lines)
    finally:
        plant.stop()
        peer.close()


def test_pulled_and_returned_device_is_survived(tmp_path: Path) -> None:
    link = tmp_path / "ttyAP"
    peer = PtyPeer(link)
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", str(link), "--baud", "115200",
                  "--max-time", "40"])  # fmt: skip
    second = None
    try:
        plant.wait_line("at 115200 baud", timeout_s=20)
        peer.pump(1.0)
        assert peer.of("ATTITUDE"), "no ATTITUDE before the pull"
        peer.close()  # cable pulled: the master end goes, the slave hangs up
        plant.wait_line("lost", timeout_s=5)
        time.sleep(1.0)  # the plant keeps trying the (dead) path meanwhile
        second = PtyPeer(link)  # plugged back: the same path, a new device behind it
        t_back = time.monotonic()
        second.pump(2.0)
        hbs = second.of("HEARTBEAT")
        assert hbs, "no HEARTBEAT after the device came back"
        print(f"\nserial returned: first HEARTBEAT {1e3 * (hbs[0][0] - t_back):.0f} ms after the path reappeared")
        second.send(_override(1300))  # data from the peer: the plant says the device is back
        second.pump(1.0)
        assert second.of("ATTITUDE")
        plant.wait_line("is back", timeout_s=5)
        assert plant.p.poll() is None, "the plant exited"
        plant.stop()
        text = "\n".join(plant.lines)
        assert "Traceback" not in text
        assert text.count("lost") == 1, text  # one notice per outage
    finally:
        plant.stop()
        peer.close()
        if second is not None:
            second.close()


def test_lockstep_over_the_pty(tmp_path: Path) -> None:
    """Stop-and-wait over the pty: each ATTITUDE answered with an override steps the plant once."""
    link = tmp_path / "ap"
    peer = PtyPeer(link)
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"{link},921600",
                  "--clock", "lockstep", "--max-time", "10"])  # fmt: skip
    try:
        plant.wait_line("lockstep", timeout_s=20)
        buf = b""
        stamps: list[tuple[float, int]] = []
        t_end = time.monotonic() + 30
        last = -1
        while time.monotonic() < t_end and plant.p.poll() is None:
            r, _, _ = select.select([peer.master], [], [], 0.2)
            if not r:
                continue
            try:
                buf = os.read(peer.master, 4096)
            except OSError:
                break
            for m in peer.mav.parse_buffer(buf) or []:
                if m.get_type() == "ATTITUDE" and m.time_boot_ms != last:
                    last = m.time_boot_ms
                    stamps.append((time.monotonic(), m.time_boot_ms))
                    peer.send(_override(1550))
        assert plant.wait(20) == 0
        times = [t for _, t in stamps]
        assert times[:3] == [0, 20, 40] and times[-1] == 10_000
        assert len(times) == 501  # one step per answered ATTITUDE, none lost
        wall = stamps[-1][0] - stamps[0][0]
        rtt = sorted(1e3 * (b[0] - a[0]) for a, b in zip(stamps, stamps[1:], strict=False))
        print(f"\npty lockstep 921600: 10 s simulated in {wall:.2f} s wall ({10 / wall:.0f}x), "
              f"ATTITUDE-to-ATTITUDE p50 {statistics.median(rtt):.2f} ms "
              f"p99 {rtt[int(0.99 * (len(rtt) - 1))]:.2f} ms")
    finally:
        plant.stop()
        peer.close()


def test_baud_too_slow_for_the_streams_is_warned(tmp_path: Path) -> None:
    link = tmp_path / "slow"
    peer = PtyPeer(link)
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"{link},9600",
                  "--max-time", "1", "--quiet"])  # fmt: skip
    try:
        assert plant.wait(30) == 0
        text = "\n".join(plant.lines)
        assert "plant to companion needs" in text and "9600 baud" in text, text
        assert "companion to plant needs" in text  # 50 overrides/s of 50 bytes: 2600 of 960 B/s
    finally:
        plant.stop()
        peer.close()


def test_a_faster_attitude_request_is_checked_against_the_baud(tmp_path: Path) -> None:
    link = tmp_path / "ap57"
    peer = PtyPeer(link)
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"{link},57600",
                  "--max-time", "20"])  # fmt: skip
    try:
        plant.wait_line("at 57600 baud", timeout_s=20)
        assert not any("warning" in line for line in plant.lines)  # 50 Hz fits 57600
        peer.send(dialect.MAVLink_command_long_message(
            1, 1, dialect.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            dialect.MAVLINK_MSG_ID_ATTITUDE, 5000, 0, 0, 0, 0, 0))  # 200 Hz  # fmt: skip
        peer.pump(0.5)
        line = plant.lines[plant.wait_line("needs", timeout_s=5)]
        assert "at 200 Hz" in line and "57600 baud" in line
    finally:
        plant.stop()
        peer.close()
