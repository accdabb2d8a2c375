"""The plant's first HEARTBEAT goes out at once: at start, and to a peer it hears for the first time.

A companion that waits for HEARTBEAT before it flies then waits for the link, not for the plant's
1 Hz schedule (up to 1 s per start in a campaign of many runs). Figures printed with ``pytest -s``.
"""

from __future__ import annotations

import sys
import time

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink)

from pymavlink import mavutil  # isort: skip

from conftest import free_udp_port  # noqa: E402
from procs import Proc  # noqa: E402


def test_heartbeat_at_once_to_a_new_peer() -> None:
    port = free_udp_port()
    plant = Proc([sys.executable, "-m", "plantsim.cli", "--connect", f"udpin:127.0.0.1:{port}",
                  "--max-time", "30"])  # fmt: skip
    conn = None
    try:
        plant.wait_line("plantsim: thesis-roll, realtime", timeout_s=20)
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                          source_component=191)  # fmt: skip
        delays = []
        for comp in (191, 192, 193):  # three new peers, at arbitrary phases of the 1 Hz schedule
            time.sleep(0.37)
            while conn.recv_match(blocking=False) is not None:
                pass  # what came meanwhile (the scheduled HEARTBEAT among it)
            conn.mav.srcComponent = comp
            t0 = time.monotonic()
            conn.mav.heartbeat_send(18, 8, 0, 0, 0)
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
            assert m is not None and m.get_srcSystem() == 1
            delays.append(time.monotonic() - t0)
        print(f"\nfirst HEARTBEAT to a new peer after {', '.join(f'{1e3 * d:.1f}' for d in delays)} ms")
        assert max(delays) < 0.2  # not up to the 1 s of the schedule
    finally:
        plant.stop()
        if conn is not None:
            conn.close()
