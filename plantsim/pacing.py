"""When simulated time advances: the realtime and lockstep pacers, sans-I/O (frames and times in).

Both pacers take the wall-clock time as an argument and return the messages to send; the server
reads the clock, owns the link and calls them.

:class:`LockstepPacer` (docs/design.md section 7): the plant sends ATTITUDE for t = 0 at start, and the
first RC_CHANNELS_OVERRIDE it accepts after sending an ATTITUDE advances the simulation by exactly one
period, after which it sends what fell due in simulated time and the ATTITUDE of the new state
(time_boot_ms advanced by the period). The pacer is stop-and-wait: the new ATTITUDE goes out after
the batch of frames that contained the stepping override, so later overrides in that batch (those
that arrived before the next ATTITUDE) only update the command for the next step. If no step happens
for ``resend_after_s`` of wall time, the latest ATTITUDE is sent again, unchanged; a resend does not
grant another step (at most one step per distinct ATTITUDE), and a lost datagram either way never
stalls the pair. Disabling ATTITUDE (interval -1) stops the stepping until it is enabled again.

:class:`RealtimePacer`: simulated time follows the wall clock from :meth:`RealtimePacer.start`, on the
autopilot's 1 ms grid; streams go out when they fall due.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from plantsim.autopilot import Autopilot, HandleResult
from protocol.codec import Frame
from protocol.errors import ConfigError
from protocol.mavlink import MAVLinkMessage

__all__ = ["LockstepPacer", "RealtimePacer", "DEFAULT_RESEND_AFTER_S"]

DEFAULT_RESEND_AFTER_S = 0.5


def _handle_frames(
    autopilot: Autopilot, frames: Iterable[Frame], wall_s: float
) -> Iterator[tuple[Frame, HandleResult]]:
    """Yield ``(frame, HandleResult)`` for good frames; count the rejected ones."""
    for f in frames:
        if not f.ok or f.msg is None:
            autopilot.note_rejected()
            continue
        yield f, autopilot.handle(f.msg, wall_s)


class LockstepPacer:
    """One simulation step of ``period_us`` per accepted override after each new ATTITUDE.

    Parameters
    ----------
    autopilot
        The vehicle (its ``config.grid_us`` should equal ``period_us`` and ``config.lockstep`` be set).
    period_us
        Simulated time per step [us].
    resend_after_s
        Wall-clock silence [s] after which the latest ATTITUDE is sent again.
    max_time_us
        Stop (``finished``) once simulated time reaches this [us]; None runs forever.
    """

    def __init__(
        self,
        autopilot: Autopilot,
        period_us: int,
        *,
        resend_after_s: float = DEFAULT_RESEND_AFTER_S,
        max_time_us: int | None = None,
    ) -> None:
        if period_us < 1:
            raise ConfigError("period", f"must be >= 1 us, got {period_us}")
        if not resend_after_s > 0.0:
            raise ConfigError("resend_after_s", f"must be > 0, got {resend_after_s}")
        self.autopilot = autopilot
        self.period_us = period_us
        self.resend_after_s = resend_after_s
        self.max_time_us = max_time_us
        self.steps = 0
        self.resends = 0
        self.finished = False
        self._armed = False  # an ATTITUDE went out since the last step
        self._last_attitude_wall: float | None = None

    def start(self, wall_s: float) -> list[MAVLinkMessage]:
        """HEARTBEAT, the streams due at t = 0, then the ATTITUDE for t = 0."""
        out = self.autopilot.start(wall_s)
        out += self._attitude(wall_s)
        self._check_finished()
        return out

    def on_frames(self, frames: Iterable[Frame], wall_s: float) -> list[MAVLinkMessage]:
        """Handle received frames in order; step on the first accepted override after an ATTITUDE.

        The returned messages go out after the whole batch, so the ATTITUDE of a step taken here
        comes last and the batch's later overrides only update the command.
        """
        ap = self.autopilot
        out: list[MAVLinkMessage] = []
        for _frame, result in _handle_frames(ap, frames, wall_s):
            out += result.replies
            if result.override_accepted and self._armed and not self.finished:
                out += ap.advance_to(ap.time_us + self.period_us, wall_s)
                self.steps += 1
                self._armed = False
                self._check_finished()
        if not self._armed and ap.attitude_enabled:
            out += self._attitude(wall_s)  # the new state, or ATTITUDE enabled again
        return out

    def poll(self, wall_s: float) -> list[MAVLinkMessage]:
        """Wall-clock business: HEARTBEAT, reports, and the ATTITUDE resend after silence."""
        out = self.autopilot.wall_due(wall_s)
        last = self._last_attitude_wall
        if (
            self._armed
            and last is not None
            and wall_s - last >= self.resend_after_s
            and self.autopilot.attitude_enabled
        ):
            out.append(self.autopilot.attitude())
            self._last_attitude_wall = wall_s
            self.resends += 1
        return out

    def next_deadline(self) -> float | None:
        """Wall time [s] by which :meth:`poll` wants to be called, None if only input matters."""
        wd = self.autopilot.next_wall_deadline()  # asked before every wait: no lists
        if self._armed and self._last_attitude_wall is not None:
            resend = self._last_attitude_wall + self.resend_after_s
            return resend if wd is None or resend < wd else wd
        return wd

    def _attitude(self, wall_s: float) -> list[MAVLinkMessage]:
        if not self.autopilot.attitude_enabled:
            return []
        self._armed = True
        self._last_attitude_wall = wall_s
        return [self.autopilot.attitude()]

    def _check_finished(self) -> None:
        if self.max_time_us is not None and self.autopilot.time_us >= self.max_time_us:
            self.finished = True


class RealtimePacer:
    """Simulated time = wall time since :meth:`start`, floored onto the autopilot's grid.

    Parameters
    ----------
    autopilot
        The vehicle (``config.grid_us`` is the realtime step, normally 1 ms).
    max_time_us
        Stop (``finished``) once simulated time reaches this [us]; None runs forever.
    """

    def __init__(self, autopilot: Autopilot, *, max_time_us: int | None = None) -> None:
        self.autopilot = autopilot
        self.max_time_us = max_time_us
        self.finished = False
        self._wall0: float | None = None
        self._grid = autopilot.config.grid_us

    @property
    def steps(self) -> int:
        """Simulation steps taken (one per grid interval of simulated time)."""
        return self.autopilot.time_us // self._grid

    def start(self, wall_s: float) -> list[MAVLinkMessage]:
        """HEARTBEAT and every stream due at t = 0; the clock starts now."""
        self._wall0 = wall_s
        return self.autopilot.start(wall_s)

    def target_us(self, wall_s: float) -> int:
        """Simulated time [us] that wall time ``wall_s`` corresponds to, on the grid."""
        assert self._wall0 is not None, "start() first"
        t = int(round((wall_s - self._wall0) * 1e6))
        t = (t // self._grid) * self._grid
        if self.max_time_us is not None:
            t = min(t, self.max_time_us)
        return max(t, self.autopilot.time_us)

    def poll(self, wall_s: float) -> list[MAVLinkMessage]:
        """Advance to ``wall_s``; return the telemetry that fell due and the wall-clock business."""
        ap = self.autopilot
        out = ap.advance_to(self.target_us(wall_s), wall_s)
        out += ap.wall_due(wall_s)
        if self.max_time_us is not None and ap.time_us >= self.max_time_us:
            self.finished = True
        return out

    def on_frames(self, frames: Iterable[Frame], wall_s: float) -> list[MAVLinkMessage]:
        """Advance to ``wall_s``, then handle the frames in order."""
        out = self.poll(wall_s)
        for _frame, result in _handle_frames(self.autopilot, frames, wall_s):
            out += result.replies
        return out

    def next_deadline(self) -> float | None:
        """Wall time [s] of the next due stream or wall-clock business."""
        if self._wall0 is None:
            return None
        ap = self.autopilot
        times = []
        due = ap.next_stream_due_us()
        if due is not None:
            times.append(self._wall0 + due * 1e-6)
        if self.max_time_us is not None:
            times.append(self._wall0 + self.max_time_us * 1e-6)
        wd = ap.next_wall_deadline()
        if wd is not None:
            times.append(wd)
        return min(times) if times else None
