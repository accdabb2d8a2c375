"""The companion and the plant over a serial line in real time: two pseudo-terminal pairs joined by a
null modem (tests/nullmodem.py), each process on its own symlink path; the companion's device pulled
out while it flies and plugged back.

Figures (``pytest -s``) come from the companion's own summary; the assertions are behaviour.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from mcap.reader import make_reader
from nullmodem import NullModem
from procs import Proc

from protocol import topics


def _events(path: Path) -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _s, c, m in make_reader(f).iter_messages(topics=[topics.EVENTS])]


def _tx_names(path: Path) -> set[str]:
    with open(path, "rb") as f:
        return {c.topic for _s, c, _m in make_reader(f).iter_messages() if c.topic.startswith("mavlink/tx/")}


def test_serial_flight_in_real_time(tmp_path: Path) -> None:
    nm = NullModem(tmp_path / "autopilot", tmp_path / "companion")
    rec = tmp_path / "flight.mcap"
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"{tmp_path / 'autopilot'},921600",
                  "--max-time", "60", "--quiet"])
    comp = Proc([sys.executable, "-m", "companion.cli", "--connect", str(tmp_path / "companion"), "--baud", "921600",
                 "--clock", "realtime", "--rate", "50", "--controller", "pi", "--duration", "6", "--json",
                 "--record", str(rec)])
    try:
        assert comp.wait(60) == 0, "\n".join(comp.lines[-20:])
        summary = json.loads(comp.stdout())
    finally:
        comp.stop()
        plant.stop()
        nm.close()
    assert summary["pilot"]["engagements"] == 1 and summary["reason"] == "duration reached", "\n".join(comp.lines)
    lat, pe = summary["timing"]["latency"], summary["timing"]["period_error"]
    steps = summary["pilot"]["controller_steps"]
    print(f"\nserial (pty pair, 921600) 50 Hz for 6 s: {steps} controller steps, sense-to-send latency "
          f"p50 {lat['p50_us']:.0f} us p99 {lat['p99_us']:.0f} us, period error p99 {pe['p99_us']:.0f} us, "
          f"missed deadlines {summary['timing']['missed_deadlines']}; bytes a->b {nm.bytes[0]}, b->a {nm.bytes[1]}")
    assert steps > 0.8 * 6 * 50  # most ticks had a fresh ATTITUDE to step on
    assert "mavlink/tx/HEARTBEAT" not in _tx_names(rec)  # the heartbeat policy: none, ever
    assert not any("Traceback" in ln for ln in comp.lines + plant.lines)


def test_pulled_and_returned_device_releases_and_reconfigures(tmp_path: Path) -> None:
    nm = NullModem(tmp_path / "ap", tmp_path / "ttyCOMPANION")
    rec = tmp_path / "flight.mcap"
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"{tmp_path / 'ap'},921600",
                  "--max-time", "60", "--quiet"])
    comp = Proc([sys.executable, "-m", "companion.cli", "--connect", f"{tmp_path / 'ttyCOMPANION'},921600",
                 "--clock", "realtime", "--controller", "pi", "--duration", "0", "--record", str(rec)])
    try:
        i = comp.wait_line("ENGAGED on ENGAGE_OK", 30)
        time.sleep(1.0)
        nm.pull(1)  # the companion's cable: its device closes and its path goes
        j = comp.wait_line("lost", 5, start=i)
        time.sleep(1.5)  # the companion keeps trying a path that is not there
        nm.plug(1)
        comp.wait_line("autopilot heartbeat is back", 10, start=j)
        comp.wait_line("ENGAGED on ENGAGE_OK", 15, start=j)
        assert comp.p.poll() is None
        comp.signal(15)
        assert comp.wait(20) == 0
    finally:
        comp.stop()
        plant.stop()
        nm.close()
    text = "\n".join(comp.lines)
    assert "Traceback" not in text
    assert len([ln for ln in comp.lines if "failsafe: serial device" in ln and "lost (" in ln]) == 1, text  # one notice
    modes = [(e["data"]["from"], e["data"]["event"], e["data"]["to"]) for e in _events(rec) if e["kind"] == "mode"]
    k = modes.index(("ENGAGED", "HEARTBEAT_LOST", "FAILSAFE"))
    # back only through a fresh configuration (heartbeat, intervals, parameters), then engaged
    assert modes[k + 1:k + 4] == [("FAILSAFE", "LINK_BACK", "CONFIGURING"), ("CONFIGURING", "CONFIGURED", "STANDBY"),
                                  ("STANDBY", "ENGAGE_OK", "ENGAGED")], modes


def test_a_baud_too_slow_for_the_loop_is_warned(tmp_path: Path) -> None:
    import os

    master, slave = os.openpty()
    link = tmp_path / "slow"
    link.symlink_to(os.ttyname(slave))
    try:
        comp = Proc([sys.executable, "-m", "companion.cli", "--connect", f"{link},9600", "--rate", "50",
                     "--connect-timeout", "1", "--quiet"])
        assert comp.wait(30) == 3  # nobody there: no autopilot within --connect-timeout
    finally:
        os.close(master)
        os.close(slave)
    text = "\n".join(comp.lines)
    # 9600 baud carries 960 B/s; 50 ATTITUDE (40 B) and 50 overrides (50 B) a second do not fit
    assert "warning: autopilot to companion needs" in text and "9600 baud" in text, text
    assert "warning: companion to autopilot needs 2500 B/s" in text, text
    assert "Traceback" not in text
