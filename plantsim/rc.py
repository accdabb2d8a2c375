"""RC input as ArduPilot takes RC_CHANNELS_OVERRIDE: per-channel override values, sentinels, timeout.

Rules (ArduPilot ``GCS_MAVLINK::handle_rc_channels_override`` and ``RC_Channel::has_override``):

- channels 1-8: 65535 leaves the channel as it is; 0 releases it back to the radio; any other value
  becomes the channel's override and restarts its timer;
- channels 9-18: 0 and 65535 leave the channel as it is; 65534 releases it; any other value overrides;
- only channels 1-16 exist (17 and 18 are parsed by the rules above and then have no effect);
- an override is in force while ``RC_OVERRIDE_TIME`` > 0 and it is younger than that; with
  ``RC_OVERRIDE_TIME`` = 0 overrides are disabled, with a negative value they never time out.

Who may send the message (SYSID_MYGCS, addressing) is the autopilot's business, not this module's.
Times are integers in [us] on whatever clock the caller uses (the plant uses simulated time, which in
realtime runs with the wall clock). There is no radio: a channel without an override reads its trim.
"""

from __future__ import annotations

import math
import operator
from array import array
from collections.abc import Sequence

from protocol.ids import RC_CHANNELS_ALL, RC_CHANNELS_LOW, RC_IGNORE, RC_RELEASE, RC_RELEASE_HIGH
from protocol.params import RC_PARAM_CHANNELS

__all__ = ["RcOverrides", "override_values", "manual_control_pwm", "MANUAL_CONTROL_AXES"]

INT16_MAX = 32767
#: MANUAL_CONTROL axis -> (offset, scaler, reversed) of ArduPlane's handle_manual_control_axes:
#: y roll, x pitch (reversed), z throttle (0..1000), r rudder; each onto its RCMAP channel.
MANUAL_CONTROL_AXES: dict[str, tuple[int, float, bool]] = {
    "y": (1000, 2000.0, False),
    "x": (1000, 2000.0, True),
    "z": (0, 1000.0, False),
    "r": (1000, 2000.0, False),
}


def manual_control_pwm(value: int, offset: int, scaler: float, reversed_: bool, lo: int, hi: int) -> int:
    """The override PWM [us] of one MANUAL_CONTROL axis, as ``GCS_MAVLINK::manual_override``.

    ``value`` INT16_MAX gives 0 (the channel is released); otherwise
    ``RCn_MIN + (RCn_MAX - RCn_MIN) * (value + offset) / scaler``, truncated to an integer as the C++
    assignment to int16 does. Out-of-range values are not clipped (ArduPilot does not either).
    """
    if value == INT16_MAX:
        return 0
    v = -value if reversed_ else value
    return int(lo + (hi - lo) * (v + offset) / scaler)


_CHANNEL_FIELDS = tuple(f"chan{i}_raw" for i in range(1, RC_CHANNELS_ALL + 1))
_channel_fields = operator.attrgetter(*_CHANNEL_FIELDS)


def override_values(msg: object) -> list[int]:
    """``chan1_raw .. chan18_raw`` of an RC_CHANNELS_OVERRIDE message, as ints (missing -> 0)."""
    try:
        # a decoded message: 18 uint16 fields, none missing (taken as ints in one pass)
        return array("H", _channel_fields(msg)).tolist()
    except (AttributeError, TypeError, ValueError, OverflowError):
        return [int(getattr(msg, name, 0) or 0) for name in _CHANNEL_FIELDS]


class RcOverrides:
    """Override state of RC channels 1-16 (index 1-based)."""

    def __init__(self) -> None:
        self._value = [0] * (RC_PARAM_CHANNELS + 1)  # 0 = no override
        self._time_us = [0] * (RC_PARAM_CHANNELS + 1)

    def apply(self, values: Sequence[int], now_us: int) -> None:
        """Apply the 18 channel values of one RC_CHANNELS_OVERRIDE received at ``now_us``."""
        value, time_us = self._value, self._time_us
        for ch, v in enumerate(values[:RC_CHANNELS_LOW], 1):
            if v != RC_IGNORE:
                value[ch] = v  # 0 releases
                time_us[ch] = now_us
        # 17 and 18 follow the same rules and then have no channel: not looked at
        for ch, v in enumerate(values[RC_CHANNELS_LOW:RC_PARAM_CHANNELS], RC_CHANNELS_LOW + 1):
            if v != RC_RELEASE and v != RC_IGNORE:
                value[ch] = RC_RELEASE if v == RC_RELEASE_HIGH else v
                time_us[ch] = now_us

    def set(self, channel: int, value: int, now_us: int) -> None:
        """Set one channel's override (0 releases it), restarting its timer (RC_Channel::set_override)."""
        if 1 <= channel <= RC_PARAM_CHANNELS:
            self._value[channel] = max(0, min(65535, int(value)))
            self._time_us[channel] = now_us

    def clear(self) -> None:
        """Release every channel."""
        for ch in range(len(self._value)):
            self._value[ch] = 0
            self._time_us[ch] = 0

    def pwm(self, channel: int, now_us: int, timeout_s: float) -> int | None:
        """The override PWM [us] in force on ``channel`` at ``now_us``, or None (the radio has it)."""
        if not 1 <= channel <= RC_PARAM_CHANNELS:
            return None
        v = self._value[channel]
        if v == 0:
            return None
        if timeout_s < 0.0:
            return v
        if timeout_s == 0.0:
            return None
        if now_us - self._time_us[channel] < timeout_s * 1e6:
            return v
        return None

    def any_in_force(self, now_us: int, timeout_s: float) -> bool:
        """Some channel has an override in force at ``now_us``: ``pwm`` is not None for one of 1-16."""
        if timeout_s == 0.0:
            return False
        if timeout_s < 0.0:
            return any(self._value)
        limit = timeout_s * 1e6
        for v, t in zip(self._value, self._time_us, strict=True):  # [0] is no channel: always 0
            if v != 0 and now_us - t < limit:
                return True
        return False

    def expiry_us(self, channel: int, timeout_s: float) -> int | None:
        """When the override on ``channel`` stops being in force [us], or None if it never will."""
        if not 1 <= channel <= RC_PARAM_CHANNELS or self._value[channel] == 0 or timeout_s <= 0.0:
            return None
        return self._time_us[channel] + math.ceil(timeout_s * 1e6)

    def raw(self, channel: int) -> int:
        """The stored override value of ``channel`` (0 = none), whatever its age."""
        return self._value[channel] if 1 <= channel <= RC_PARAM_CHANNELS else 0
