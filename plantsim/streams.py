"""Which periodic messages are due when: per-message intervals on a fixed grid of due times.

A schedule knows nothing of clocks: times are integers in [us] on the caller's time base (simulated
time for the telemetry streams, wall time for HEARTBEAT). Due times stay on the grid
``start + k * interval``; a caller that looks late gets each due message once, not a burst.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from protocol.mavlink import dialect

__all__ = [
    "StreamSchedule",
    "DEFAULT_SIM_INTERVALS_US",
    "DEFAULT_WALL_INTERVALS_US",
    "MIN_INTERVAL_US",
    "DISABLED",
]

MIN_INTERVAL_US = 1000  # faster requests are served at 1 kHz
DISABLED = -1

#: Telemetry streams on simulated time: ATTITUDE 50 Hz, SERVO_OUTPUT_RAW 10 Hz, RC_CHANNELS 4 Hz,
#: SYS_STATUS and SYSTEM_TIME 1 Hz.
DEFAULT_SIM_INTERVALS_US: Mapping[int, int] = {
    dialect.MAVLINK_MSG_ID_ATTITUDE: 20_000,
    dialect.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 100_000,
    dialect.MAVLINK_MSG_ID_RC_CHANNELS: 250_000,
    dialect.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    dialect.MAVLINK_MSG_ID_SYSTEM_TIME: 1_000_000,
}
#: Streams on the wall clock: HEARTBEAT 1 Hz.
DEFAULT_WALL_INTERVALS_US: Mapping[int, int] = {dialect.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000}


class StreamSchedule:
    """Intervals and next due times of a set of messages (ids), in [us].

    Parameters
    ----------
    defaults
        message id -> default interval [us]; these are the only ids the schedule serves.
    """

    def __init__(self, defaults: Mapping[int, int]) -> None:
        self.defaults = dict(defaults)
        self._interval = dict(defaults)  # id -> interval_us, or DISABLED
        self._next: dict[int, int] = {}

    def __contains__(self, msg_id: object) -> bool:
        return msg_id in self.defaults

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(self.defaults)

    def start(self, now_us: int) -> None:
        """Make every enabled stream due at ``now_us``."""
        self._next = {i: now_us for i, iv in self._interval.items() if iv != DISABLED}

    def interval_us(self, msg_id: int) -> int:
        """Current interval [us] of ``msg_id``, :data:`DISABLED` (-1) when off."""
        return self._interval[msg_id]

    def set_interval(self, msg_id: int, interval_us: int, now_us: int) -> int:
        """Set ``msg_id``'s interval as MAV_CMD_SET_MESSAGE_INTERVAL does; return the interval used.

        ``interval_us`` -1 disables, 0 restores the default, > 0 sets it (at least
        :data:`MIN_INTERVAL_US`). The next message is due one new interval from ``now_us``.

        Raises
        ------
        KeyError
            For an id this schedule does not serve.
        ValueError
            For an interval below -1.
        """
        if msg_id not in self.defaults:
            raise KeyError(msg_id)
        if interval_us < DISABLED:
            raise ValueError(f"interval {interval_us} us: must be -1, 0 or > 0")
        if interval_us == DISABLED:
            self._interval[msg_id] = DISABLED
            self._next.pop(msg_id, None)
            return DISABLED
        iv = self.defaults[msg_id] if interval_us == 0 else max(MIN_INTERVAL_US, int(interval_us))
        self._interval[msg_id] = iv
        self._next[msg_id] = now_us + iv
        return iv

    def next_due_us(self, ids: Iterable[int] | None = None) -> int | None:
        """Earliest due time [us] of the enabled streams among ``ids`` (default all), None if none."""
        if ids is None:
            return min(self._next.values()) if self._next else None
        times = [self._next[i] for i in ids if i in self._next]
        return min(times) if times else None

    def due(self, now_us: int, ids: Iterable[int] | None = None) -> list[int]:
        """The ids due at ``now_us`` (in schedule order), each moved to its next grid time after it."""
        out = []
        for i in list(self._next) if ids is None else ids:
            t = self._next.get(i)
            if t is None or t > now_us:
                continue
            iv = self._interval[i]
            missed = (now_us - t) // iv + 1
            self._next[i] = t + missed * iv
            out.append(i)
        return out
