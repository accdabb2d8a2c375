"""The plant's main loop: the only code that reads the clock, waits on the link and sends.

:func:`run` opens the link, builds the :class:`~plantsim.autopilot.Autopilot` and the pacer for the
chosen clock, and loops: wait for input or the pacer's next deadline, hand frames and the time to the
pacer, send what it returns. In realtime the wait sleeps until ``spin_s`` before a deadline and then
polls the link without sleeping, because this kind of VM wakes sleepers 0.05-3 ms late (DESIGN.md
section 8); in lockstep it polls for ``lockstep_poll_s`` after each send (the answer is usually that
quick), then blocks until input or the next wall-clock deadline.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

from plantsim.autopilot import Autopilot, AutopilotConfig
from plantsim.dynamics import SimulationConfig
from plantsim.link import DEFAULT_CONNECT, Link, open_link, parse_connect
from plantsim.models import model_label
from plantsim.pacing import DEFAULT_RESEND_AFTER_S, LockstepPacer, RealtimePacer
from protocol.errors import ConfigError
from protocol.signing import signing_timestamp

__all__ = ["ClockKind", "ServerConfig", "RunSummary", "run", "describe"]

_MAX_WAIT_S = 0.1  # longest single wait, so a stop request is noticed within this
_REALTIME_GRID_US = 1000


class ClockKind(str, Enum):
    """``--clock``: what drives simulated time."""

    REALTIME = "realtime"
    LOCKSTEP = "lockstep"


@dataclass(frozen=True)
class ServerConfig:
    """Everything ``plantsim`` is started with (the CLI builds one from its flags).

    Parameters
    ----------
    connect
        pymavlink connection string (``--connect``).
    clock
        Realtime or lockstep (``--clock``).
    period_s
        Lockstep step [s] (``--period``) in [0.001, 1], used rounded to the microsecond.
    seed
        Simulation seed (``--seed``); None for an unpredictable one.
    sim
        The simulation (model, noise, disturbance).
    max_time_s
        Stop after this much simulated time [s] (``--max-time``); None runs forever.
    resend_after_s
        Lockstep: resend the latest ATTITUDE after this much wall-clock silence [s].
    spin_s
        Realtime: busy-wait this long [s] before each deadline instead of sleeping.
    lockstep_poll_s
        Lockstep: after sending, poll the link without sleeping for this long [s] before
        blocking, since the peer's answer usually comes sooner than a sleeping wake-up
        (measured: about 100 instead of 70 simulated s per wall s at 50 Hz).
    """

    connect: str = DEFAULT_CONNECT
    clock: ClockKind = ClockKind.REALTIME
    period_s: float = 0.02
    seed: int | None = None
    sim: SimulationConfig = field(default_factory=SimulationConfig)
    max_time_s: float | None = None
    resend_after_s: float = DEFAULT_RESEND_AFTER_S
    spin_s: float = 0.001
    lockstep_poll_s: float = 0.0005
    signing_key: bytes | None = field(default=None, repr=False)  # never printed
    require_signing: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "clock", ClockKind(self.clock))
        p = self.period_s
        if not (math.isfinite(p) and 0.001 <= p <= 1.0):
            raise ConfigError("--period", f"must be between 0.001 and 1 s, got {p!r}")
        m = self.max_time_s
        if m is not None and not (math.isfinite(m) and m > 0.0):
            raise ConfigError("--max-time", f"must be a positive number of seconds, got {m!r}")
        if self.seed is not None and not 0 <= self.seed < 2**63:
            raise ConfigError("--seed", f"must be in [0, 2**63), got {self.seed}")
        if not (math.isfinite(self.spin_s) and 0.0 <= self.spin_s <= 0.01):
            raise ConfigError("spin_s", f"must be in [0, 0.01] s, got {self.spin_s}")
        if not (math.isfinite(self.lockstep_poll_s) and 0.0 <= self.lockstep_poll_s <= 0.01):
            raise ConfigError(
                "lockstep_poll_s", f"must be in [0, 0.01] s, got {self.lockstep_poll_s}"
            )
        parse_connect(self.connect)
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ConfigError("--signing-key-file", "a MAVLink signing key is 32 bytes")
        if self.require_signing and self.signing_key is None:
            raise ConfigError("--require-signing", "needs a key: --signing-key-file or --signing-key-env")

    @property
    def period_us(self) -> int:
        return int(round(self.period_s * 1e6))


@dataclass(frozen=True)
class RunSummary:
    """What a run did (the CLI prints it as one line at exit)."""

    reason: str  # "max-time", "stopped", "peer closed"
    steps: int  # lockstep periods, or realtime grid steps (1 ms)
    internal_steps: int
    sim_time_s: float
    wall_time_s: float
    frames_in: int
    frames_out: int
    rejected: int
    resends: int
    overrides_accepted: int
    signing: bool = False
    unsigned_rejected: int = 0
    bad_signature: int = 0
    replay_rejected: int = 0

    def line(self) -> str:
        return (
            f"plantsim: exit ({self.reason}): {self.steps} steps, {self.sim_time_s:.3f} s simulated in "
            f"{self.wall_time_s:.3f} s, frames in {self.frames_in} (rejected {self.rejected}), "
            f"frames out {self.frames_out}, overrides {self.overrides_accepted}, resends {self.resends}"
            + (f", signing: unsigned {self.unsigned_rejected} / bad {self.bad_signature} / replayed "
               f"{self.replay_rejected} rejected" if self.signing else "")
        )


def describe(config: ServerConfig) -> str:
    """The one-line ready message, e.g. ``plantsim: thesis-roll, lockstep 0.02 s, udpout:127.0.0.1:14550``."""
    clock = (
        f"lockstep {config.period_us / 1e6:g} s"
        if config.clock == ClockKind.LOCKSTEP
        else "realtime"
    )
    extras = []
    if config.sim.roll_noise_rad > 0:
        extras.append(f"noise {math.degrees(config.sim.roll_noise_rad):g} deg")
    if config.sim.disturbance:
        extras.append("disturbance")
    if config.seed is not None:
        extras.append(f"seed {config.seed}")
    tail = (", " + ", ".join(extras)) if extras else ""
    return f"plantsim: {model_label(config.sim.model)}, {clock}, {config.connect}{tail}"


def run(
    config: ServerConfig,
    *,
    stop: Callable[[], bool] = lambda: False,
    on_ready: Callable[[str], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    link: Link | None = None,
) -> RunSummary:
    """Serve the plant until ``stop()`` is true, the peer goes, or ``max_time_s`` is simulated.

    Parameters
    ----------
    config
        What to run.
    stop
        Polled at least every 0.1 s; return True to end the run cleanly.
    on_ready
        Called once with :func:`describe`'s line when the link is open and the first messages went out.
    clock
        Monotonic wall clock [s].
    link
        An already open link (default: :func:`~plantsim.link.open_link` of ``config.connect``).

    Raises
    ------
    ConfigError
        For a connection that cannot be opened (naming ``--connect``).
    """
    own_link = link is None
    link = open_link(config.connect) if link is None else link
    if config.signing_key is not None:
        # sign what we send; with require_signing, drop unsigned, badly signed and replayed input
        # (counted in SYS_STATUS errors_comm), as ArduPilot does once signing is set up
        link.codec.setup_signing(
            config.signing_key, link_id=0, timestamp=signing_timestamp(time.time()),
            allow_unsigned=not config.require_signing,
        )
    lockstep = config.clock == ClockKind.LOCKSTEP
    try:
        ap = Autopilot(
            AutopilotConfig(
                sim=config.sim,
                seed=config.seed,
                grid_us=config.period_us if lockstep else _REALTIME_GRID_US,
                lockstep=lockstep,
            ),
            link_counters=link.codec.counters,
            unix_offset_s=time.time() - clock(),
        )
        max_us = None if config.max_time_s is None else int(round(config.max_time_s * 1e6))
        pacer: LockstepPacer | RealtimePacer
        if lockstep:
            pacer = LockstepPacer(
                ap, config.period_us, resend_after_s=config.resend_after_s, max_time_us=max_us
            )
        else:
            pacer = RealtimePacer(ap, max_time_us=max_us)
        spin = 0.0 if lockstep else config.spin_s
        wall0 = clock()
        link.send(pacer.start(wall0))
        if on_ready is not None:
            on_ready(describe(config))
        reason = "stopped"
        busy_s = config.lockstep_poll_s if lockstep else 0.0
        busy_until = wall0 + busy_s
        while True:
            if pacer.finished:
                reason = "max-time"
                break
            if link.closed:
                reason = "peer closed"
                break
            if stop():
                break
            now = clock()
            deadline = pacer.next_deadline()
            wait = _MAX_WAIT_S if deadline is None else min(_MAX_WAIT_S, deadline - now)
            if now < busy_until:
                readable = link.wait(0.0)  # lockstep: the answer usually comes within microseconds
            else:
                readable = link.wait(wait - spin if wait > spin else 0.0)
            now = clock()
            if readable:
                frames = link.read()
                if frames:
                    link.send(pacer.on_frames(frames, now))
                    busy_until = now + busy_s
                    continue
            if deadline is not None and now >= deadline:
                link.send(pacer.poll(now))
        wall = clock() - wall0
        c = link.codec.counters
        return RunSummary(
            reason=reason,
            steps=pacer.steps,
            internal_steps=ap.sim.internal_steps,
            sim_time_s=ap.time_s,
            wall_time_s=wall,
            frames_in=c.frames_ok,
            frames_out=c.frames_out,
            rejected=c.rejected + ap.counters.values_rejected,
            resends=getattr(pacer, "resends", 0),
            overrides_accepted=ap.counters.overrides_accepted,
            signing=link.codec.signing,
            unsigned_rejected=c.unsigned_rejected,
            bad_signature=c.bad_signature,
            replay_rejected=c.replay_rejected,
        )
    finally:
        if own_link:
            link.close()
