"""Start-up exchange with an autopilot: set the ATTITUDE rate (511) and read the RC mapping.

Sans-I/O: messages and the time go in, messages to send come out; retries run on the time argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from protocol import ids
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import param_id_str
from protocol.pwm import RcChannelMap

__all__ = ["Handshake", "RcConfig"]


@dataclass(frozen=True)
class RcConfig:
    """Which RC channel is the aileron and how it maps PWM."""

    roll_channel: int = 1
    rc_map: RcChannelMap = RcChannelMap()


@dataclass
class Handshake:
    """Request the ATTITUDE interval and read RCMAP_ROLL and RC<n>_MIN/TRIM/MAX/REVERSED.

    Parameters
    ----------
    target_system, target_component
        The autopilot.
    attitude_interval_us
        The ATTITUDE interval to request [us].
    retry_s
        Time between retries of an unanswered request [s].
    max_tries
        Tries per request before giving up on it (the interval) or failing (the parameters).
    """

    target_system: int
    target_component: int
    attitude_interval_us: int
    retry_s: float = 1.0
    max_tries: int = 5
    interval_result: int | None = None  # MAV_RESULT of the 511 ACK, None if never answered
    params: dict[str, float] = field(default_factory=dict)
    failed: str | None = None
    warnings: list[str] = field(default_factory=list)
    _pending: dict[str, tuple[float, int]] = field(default_factory=dict)  # key -> (last sent, tries)
    _interval_done: bool = False

    # -- what we need --------------------------------------------------------------------------
    def _wanted_params(self) -> list[str]:
        if "RCMAP_ROLL" not in self.params:
            return ["RCMAP_ROLL"]
        ch = int(self.params["RCMAP_ROLL"])
        return [f"RC{ch}_{s}" for s in ("MIN", "TRIM", "MAX", "REVERSED") if f"RC{ch}_{s}" not in self.params]

    @property
    def done(self) -> bool:
        return self.failed is None and self._interval_done and not self._wanted_params()

    def result(self) -> RcConfig:
        ch = int(self.params["RCMAP_ROLL"])
        rc = RcChannelMap(
            min_pwm=int(self.params[f"RC{ch}_MIN"]),
            trim_pwm=int(self.params[f"RC{ch}_TRIM"]),
            max_pwm=int(self.params[f"RC{ch}_MAX"]),
            reversed=bool(int(self.params[f"RC{ch}_REVERSED"])),
        )
        return RcConfig(roll_channel=ch, rc_map=rc)

    # -- messages ------------------------------------------------------------------------------
    def _interval_msg(self) -> MAVLinkMessage:
        return dialect.MAVLink_command_long_message(
            self.target_system, self.target_component, ids.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            float(dialect.MAVLINK_MSG_ID_ATTITUDE), float(self.attitude_interval_us), 0, 0, 0, 0, 0,
        )

    def _param_msg(self, name: str) -> MAVLinkMessage:
        return dialect.MAVLink_param_request_read_message(
            self.target_system, self.target_component, name.encode("ascii"), -1
        )

    def poll(self, now_s: float) -> list[MAVLinkMessage]:
        """Messages due now: first requests and retries."""
        if self.failed is not None:
            return []
        out: list[MAVLinkMessage] = []
        keys: list[str] = [] if self._interval_done else ["#interval"]
        keys += self._wanted_params()
        for key in keys:
            last, tries = self._pending.get(key, (-1e18, 0))
            if now_s - last < self.retry_s:
                continue
            if tries >= self.max_tries:
                if key == "#interval":
                    self._interval_done = True
                    self.warnings.append(
                        f"no COMMAND_ACK for SET_MESSAGE_INTERVAL(ATTITUDE) after {tries} tries; flying on the autopilot's own rate"
                    )
                    continue
                self.failed = f"parameter {key} not answered after {tries} tries"
                return []
            self._pending[key] = (now_s, tries + 1)
            out.append(self._interval_msg() if key == "#interval" else self._param_msg(key))
        return out

    def on_message(self, msg: MAVLinkMessage, now_s: float) -> list[MAVLinkMessage]:
        """Take a message from the autopilot; return follow-up requests (may be empty)."""
        if msg.get_srcSystem() != self.target_system:
            return []
        name = msg.get_type()
        if name == "COMMAND_ACK" and msg.command == ids.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.interval_result = int(msg.result)
            self._interval_done = True
            if msg.result != dialect.MAV_RESULT_ACCEPTED:
                self.warnings.append(
                    f"SET_MESSAGE_INTERVAL(ATTITUDE) answered with result {msg.result}; flying on the autopilot's own rate"
                )
            return []
        if name == "PARAM_VALUE":
            pname = param_id_str(msg.param_id)
            if pname == "RCMAP_ROLL" or (pname.startswith("RC") and "_" in pname):
                value = float(msg.param_value)
                if not math.isfinite(value) or (pname == "RCMAP_ROLL" and not 1 <= value <= 18):
                    self.warnings.append(f"ignored {pname} = {value!r} from the autopilot")
                    return []
                self.params[pname] = value
                self._pending.pop(pname, None)
                return self.poll(now_s)
        return []
