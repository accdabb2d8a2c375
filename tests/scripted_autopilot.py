"""A small scripted autopilot on a real UDP socket, for engagement and failsafe tests of the companion.

It frames with the project's codec like any peer would, and its behaviour (mode, whether it sends
heartbeats or ATTITUDE, its parameters) is switched by the test while the companion flies.
"""

from __future__ import annotations

import socket
import threading
import time

from protocol.codec import Codec
from protocol.mavlink import dialect as d


class ScriptedAutopilot:
    def __init__(self, params: dict[str, float] | None = None, mode: int = 0, hb_period_s: float = 0.2,
                 att_period_s: float = 0.02) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.005)
        self.port = self.sock.getsockname()[1]
        self.codec = Codec(1, 1)
        self.params = {"RCMAP_ROLL": 1, "RC1_MIN": 1100, "RC1_TRIM": 1500, "RC1_MAX": 1900, "RC1_REVERSED": 0,
                       "RC2_MIN": 1100, "RC2_TRIM": 1500, "RC2_MAX": 1900, "RC2_REVERSED": 0,
                       # ArduPilot 4.7's override rules, so the companion's handshake can judge them
                       "MAV_GCS_SYSID": 255, "MAV_GCS_SYSID_HI": 0, "RC_OPTIONS": 0, "RC_OVERRIDE_TIME": 3.0}
        self.params.update(params or {})
        self.mode = mode
        self.send_heartbeat = True
        self.send_attitude = True
        self.roll = 0.0  # [rad] the ATTITUDE roll sent (a test may make it wild)
        self.hb_period_s = hb_period_s
        self.att_period_s = att_period_s
        self.peer = None
        self.overrides: list[tuple[float, object]] = []
        self.received: list[object] = []
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        self.sock.close()

    def _send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(self.codec.encode(msg), self.peer)

    def _run(self) -> None:
        next_hb = next_att = 0.0
        while not self._stop.is_set():
            now = time.monotonic() - self._t0
            try:
                data, addr = self.sock.recvfrom(65535)
                self.peer = addr
                for f in self.codec.feed(data):
                    if f.ok:
                        self._handle(f.msg, now)
            except TimeoutError:
                pass
            if self.peer is None:
                continue
            if self.send_heartbeat and now >= next_hb:
                next_hb = now + self.hb_period_s
                self._send(d.MAVLink_heartbeat_message(d.MAV_TYPE_FIXED_WING, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                       d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED,
                                                       self.mode, d.MAV_STATE_ACTIVE, 3))
            if self.send_attitude and now >= next_att:
                next_att = now + self.att_period_s
                self._send(d.MAVLink_attitude_message(int(now * 1000), self.roll, 0.0, 0.0, 0.0, 0.0, 0.0))

    def _handle(self, msg, now) -> None:
        self.received.append(msg)
        name = msg.get_type()
        if name == "RC_CHANNELS_OVERRIDE":
            self.overrides.append((now, msg))
        elif name == "PARAM_REQUEST_READ":
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            if pid in self.params:
                self._send(d.MAVLink_param_value_message(pid.encode(), float(self.params[pid]),
                                                         d.MAV_PARAM_TYPE_REAL32, len(self.params), 0))
        elif name == "COMMAND_LONG":
            self._send(d.MAVLink_command_ack_message(msg.command, d.MAV_RESULT_ACCEPTED, 0, 0,
                                                     msg.get_srcSystem(), msg.get_srcComponent()))

    def chan(self, msg, n: int) -> int:
        return getattr(msg, f"chan{n}_raw")

    def wait_for(self, pred, timeout_s: float = 10.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.01)
        return False
