"""A test-side excitation flight: a pymavlink GCS drives plantsim (real process, real UDP, lockstep)
with an open-loop aileron signal and records ATTITUDE and the commanded aileron to MCAP in the
companion's topics and fields (``mavlink/rx/ATTITUDE``, ``companion/control``), for identification
tests of plants the companion's own ``--excite`` flights cover too."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable

from mcap.writer import Writer

import protocol.mavlink  # noqa: F401  (MAVLINK20 before pymavlink.mavutil)
from protocol import topics

from pymavlink import mavutil  # isort: skip

from conftest import free_udp_port  # noqa: E402
from procs import plant  # noqa: E402

_FULL_SCALE_DEG = 21.5  # RC1 1100/1500/1900 us <-> +-21.5 deg, as the companion maps it


def excite_flight(path: str, signal_deg: Callable[[float], float], seconds: float, *plant_args: str,
                  settle_s: float = 1.0, model: str = "thesis-roll") -> int:
    """Fly ``settle_s`` at trim, then ``signal_deg(t)`` for ``seconds``; return ATTITUDE samples recorded."""
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    pl = plant(port, "--clock", "lockstep", "--max-time", f"{settle_s + seconds + 0.02:g}", *plant_args)
    n = 0
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata(topics.CONFIG_METADATA, {"config": json.dumps({"model": model})})
        sa = w.register_schema("ATTITUDE", "jsonschema", b"{}")
        sc = w.register_schema("companion.control", "jsonschema", b"{}")
        ca = w.register_channel("mavlink/rx/ATTITUDE", topics.JSON_ENCODING, sa)
        cc = w.register_channel(topics.CONTROL, topics.JSON_ENCODING, sc)
        last = None
        deadline = time.monotonic() + 120.0
        try:
            while time.monotonic() < deadline and pl.p.poll() is None:
                m = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
                if m is None or m.time_boot_ms == last:
                    continue
                last = m.time_boot_ms
                t = m.time_boot_ms * 1e-3
                u = signal_deg(t - settle_s) if t >= settle_s else 0.0
                u = max(-_FULL_SCALE_DEG, min(_FULL_SCALE_DEG, u))
                pwm = int(round(1500 + 400 * u / _FULL_SCALE_DEG))
                now = time.time_ns()
                w.add_message(ca, now, json.dumps({"time_boot_ms": m.time_boot_ms, "roll": m.roll}).encode(),
                              m.time_boot_ms * 1_000_000)
                w.add_message(cc, now, json.dumps({
                    "mode": "ENGAGED", "stepped": True, "attitude_time_boot_ms": m.time_boot_ms,
                    "aileron_deg": (pwm - 1500) * _FULL_SCALE_DEG / 400, "aileron_pwm": pwm,
                    "terms": {"trim_deg": 0.0, "excitation_deg": u}}).encode(), m.time_boot_ms * 1_000_000)
                n += 1
                gcs.mav.rc_channels_override_send(1, 1, pwm, 65535, 65535, 65535, 65535, 65535, 65535, 65535)
            assert pl.wait(30) == 0, "\n".join(pl.lines)
        finally:
            pl.stop()
            gcs.close()
            w.finish()
    return n


__all__ = ["excite_flight", "math"]
