"""The companion behind MAVProxy, as in the field: plant -> MAVProxy (router) -> companion, lockstep.

MAVProxy is a real third-party GCS and router; the companion must fly through it unchanged.
"""

from __future__ import annotations

import importlib.util
import json
import socket
import subprocess
import sys
import time

import pytest
from conftest import free_udp_port
from procs import ENV, companion, plant

pytestmark = [
    pytest.mark.mavproxy,
    pytest.mark.skipif(importlib.util.find_spec("MAVProxy") is None,
                       reason="MAVProxy is not installed (pip install --no-deps mavproxy pyserial)"),
]


def _bound(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def test_companion_flies_through_mavproxy(tmp_path):
    master, out = free_udp_port(), free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(out, "--clock", "lockstep", "--duration", "20", "--controller", "pi", "--record", str(rec),
                     "--json", "--connect-timeout", "40")
    mp = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{master}",
         f"--out=udpout:127.0.0.1:{out}", "--daemon", "--non-interactive", "--no-state",
         f"--state-basedir={tmp_path}"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=ENV)
    pl = None
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and mp.poll() is None and not _bound(master):
            time.sleep(0.05)
        assert mp.poll() is None, "MAVProxy exited early"
        pl = plant(master, "--clock", "lockstep", "--quiet")
        assert comp.wait(120) == 0, "\n".join(comp.lines[-30:])
        summary = json.loads(comp.stdout())
    finally:
        if pl:
            pl.stop()
        comp.stop()
        if mp.poll() is None:
            mp.terminate()
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
    assert summary["reason"] == "duration reached"
    assert summary["pilot"]["ticks"] >= 1000 and summary["pilot"]["engagements"] == 1
    from tools.logs.columns import read_flight
    from tools.logs.metrics import flight_step_metrics

    m = flight_step_metrics(read_flight(str(rec)))["true_roll"]
    # 20 s of the thesis PI's 30 deg step through a router: the roll has come most of the way
    assert 0.9 < m["final_value"] < 1.1
