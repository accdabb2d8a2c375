"""MAVProxy, a real third-party ground station, flies plantsim headless: it sees ATTITUDE, `rc 1 1700` works."""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink.mavutil)

from pymavlink import mavutil  # isort: skip

from conftest import free_udp_port  # noqa: E402

pytestmark = [
    pytest.mark.mavproxy,
    pytest.mark.skipif(
        importlib.util.find_spec("MAVProxy") is None,
        reason="MAVProxy is not installed (pip install --no-deps mavproxy pyserial)",
    ),
]

ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")


def _udp_port_bound(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _stop(proc: subprocess.Popen[str]) -> str:
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=5)
    return out or ""


def test_mavproxy_sees_attitude_and_rc_override_moves_the_aileron(tmp_path: Path) -> None:
    master_port = free_udp_port()
    out_port = free_udp_port()
    # an observer on MAVProxy's output: what MAVProxy forwards, it has received and parsed
    observer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", source_system=250)
    mavproxy = subprocess.Popen(
        [
            sys.executable, "-m", "MAVProxy.mavproxy",
            f"--master=udpin:127.0.0.1:{master_port}",
            f"--out=udpout:127.0.0.1:{out_port}",
            "--daemon", "--non-interactive", "--no-state", f"--state-basedir={tmp_path}",
            "--cmd=rc 1 1700; watch ATTITUDE",
        ],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=ENV,
    )  # fmt: skip
    plant = None
    try:
        # MAVProxy listens (udpin) where the plant sends: it must be up before the plant starts
        deadline = time.monotonic() + 20.0
        while (
            time.monotonic() < deadline
            and mavproxy.poll() is None
            and not _udp_port_bound(master_port)
        ):
            time.sleep(0.05)
        assert mavproxy.poll() is None, "MAVProxy exited early"
        plant = subprocess.Popen(
            [sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{master_port}", "--max-time", "60"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV,
        )  # fmt: skip
        seen_attitude = False
        servo1 = None
        deadline = time.monotonic() + 25.0
        while time.monotonic() < deadline:
            m = observer.recv_match(
                type=["ATTITUDE", "SERVO_OUTPUT_RAW"], blocking=True, timeout=0.5
            )
            if m is None or m.get_srcSystem() != 1:
                continue
            if m.get_type() == "ATTITUDE":
                seen_attitude = True
            else:
                servo1 = m.servo1_raw
                if servo1 == 1700 and seen_attitude:
                    break
        assert seen_attitude, "no ATTITUDE came through MAVProxy"
        assert servo1 == 1700, (
            f"SERVO_OUTPUT_RAW servo1 = {servo1}, expected 1700 after 'rc 1 1700'"
        )
    finally:
        text = _stop(mavproxy)
        if plant is not None:
            _stop(plant)
        observer.close()
    assert "< ATTITUDE {time_boot_ms" in text  # MAVProxy's own `watch ATTITUDE` output
    # SYS_STATUS as a healthy Plane sends it: MAVProxy's fence module reads a missing GEOFENCE
    # health bit as a breach, its link module a missing RC receiver health bit as RC failsafe
    assert "fence breach" not in text.lower(), text[-2000:]
    assert "Traceback" not in text
