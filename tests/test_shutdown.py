"""Stopping the companion the way a terminal, systemd or `timeout` does loses nothing.

Real processes: a lockstep plant, the companion in its own session (so a signal can go to its whole
process group, as systemd's and `timeout`'s do) and its recorder's writer process. Each case signals
mid-flight and then reads the file with plain ``mcap.reader.make_reader`` (an unindexed file has no
summary there) and checks it against the companion's own summary.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from mcap.reader import make_reader
from procs import companion, plant


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(x) for x in f.read().split()]


def _writer(pid: int, rec: Path) -> list[int]:
    """The recorder's writer among the companion's children: the one with the recording open (a plan
    controller's solver process is another child, and both may be forks, with the companion's
    command line)."""
    def has_open(c: int) -> bool:
        try:
            fds = os.listdir(f"/proc/{c}/fd")
        except OSError:
            return False
        for fd in fds:
            try:
                if os.readlink(f"/proc/{c}/fd/{fd}") == os.path.realpath(rec):
                    return True
            except OSError:
                continue
        return False
    return [c for c in _children(pid) if has_open(c)]


def _read(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary: the file was not finished"
        for _s, ch, _m in reader.iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
        assert sum(counts.values()) == summary.statistics.message_count
    return counts


@pytest.mark.parametrize(("target", "sig", "clock"), [
    ("companion", signal.SIGTERM, "lockstep"), ("companion", signal.SIGINT, "lockstep"),
    ("writer", signal.SIGTERM, "lockstep"), ("group", signal.SIGTERM, "lockstep"),
    ("group", signal.SIGINT, "lockstep"),
    ("group", signal.SIGTERM, "realtime"),  # the realtime recorder never blocks the loop: drops would count
])
def test_signal_mid_flight_leaves_an_indexed_complete_file(tmp_path, udp_port, target, sig, clock):
    rec = tmp_path / "flight.mcap"
    comp = companion(udp_port, "--clock", clock, "--duration", "300", "--record", str(rec), "--json",
                     new_session=True)
    pl = plant(udp_port, "--clock", clock, "--seed", "1", "--quiet")
    try:
        comp.wait_line(r"STANDBY -> ENGAGED", 20)
        # mid-flight: the recording has flushed chunks behind it and records in the pipe
        import time

        time.sleep(1.0 if clock == "lockstep" else 3.0)
        assert comp.p.poll() is None, "the flight ended before the signal"
        writer = _writer(comp.p.pid, rec)
        assert len(writer) == 1
        if target == "companion":
            os.kill(comp.p.pid, sig)
        elif target == "writer":
            os.kill(writer[0], sig)
        else:
            os.killpg(os.getpgid(comp.p.pid), sig)
        rc = comp.wait(60)
        out = comp.stdout()
    finally:
        comp.stop()
        pl.stop()
    summary = json.loads(out)
    counts = _read(rec)
    recd = summary["recorder"]
    # the summary is truthful: what it says was written is what the file holds, nothing dropped
    assert recd["error"] is None
    assert recd["dropped"] == 0 or clock == "realtime"
    assert recd["written"] == sum(counts.values())
    sent = summary["link"]["frames_out"]
    kept = counts.get("mavlink/raw/tx", 0)
    assert kept >= 0.99 * sent, f"{kept} of {sent} sent frames in the file"
    print(f"{clock} {target} {signal.Signals(sig).name}: exit {rc}, {kept} of {sent} sent frames and "
          f"{counts.get('mavlink/raw/rx', 0)} of {summary['link']['frames_ok']} received in the file, "
          f"{recd['written']} messages, {recd['dropped']} dropped")
    assert counts.get("companion/control", 0) >= 0.99 * summary["pilot"]["ticks"]
    if target == "writer":
        # the writer outlives a signal of its own: the flight goes on to the end
        assert rc == 0 and summary["reason"] == "duration reached"
    else:
        assert rc == 0 and summary["reason"] == "stopped by signal"
        assert summary["final_mode"] == "STOPPED"


def test_existing_recording_survives_a_second_run(tmp_path, udp_port):
    rec = tmp_path / "flight.mcap"
    comp = companion(udp_port, "--clock", "lockstep", "--duration", "5", "--record", str(rec), "--quiet")
    pl = plant(udp_port, "--clock", "lockstep", "--seed", "1", "--quiet")
    try:
        assert comp.wait(60) == 0
    finally:
        pl.stop()
    before = rec.read_bytes()
    assert len(before) > 10_000
    again = companion(udp_port, "--clock", "lockstep", "--duration", "5", "--record", str(rec), "--quiet")
    assert again.wait(20) == 2
    assert any("already exists" in line and "--overwrite" in line for line in again.lines)
    assert rec.read_bytes() == before
    _read(rec)


def test_sitl_out_refuses_a_directory_that_holds_a_flight(tmp_path):
    import subprocess
    import sys

    (tmp_path / "flight.mcap").write_bytes(b"previous flight")
    p = subprocess.run([sys.executable, "-m", "tools", "sitl", "--out", str(tmp_path), "--no-plot"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--out" in p.stderr and "already holds a flight" in p.stderr
    assert (tmp_path / "flight.mcap").read_bytes() == b"previous flight"
    assert "Traceback" not in p.stderr
