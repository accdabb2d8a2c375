"""What drives time in a run: the one ``--clock`` of both processes."""

from __future__ import annotations

from enum import Enum

__all__ = ["ClockKind"]


class ClockKind(str, Enum):
    """``--clock``: the wall clock, or the plant's steps paced by the companion's commands."""

    REALTIME = "realtime"
    """Wall clock: the companion schedules fixed-rate deadlines, the plant steps in real time."""
    LOCKSTEP = "lockstep"
    """One plant step per command: the companion ticks on each new ATTITUDE, the plant waits for it."""
