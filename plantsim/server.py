"""The plant's main loop: the only code that reads the clock, waits on the link and sends.

:func:`run` opens the link, builds the :class:`~plantsim.autopilot.Autopilot` and the pacer for the
chosen clock, and loops: wait for input or the pacer's next deadline, hand frames and the time to the
pacer, send what it returns. In realtime the wait sleeps until ``spin_s`` before a deadline and then
polls the link without sleeping, because this kind of VM wakes sleepers 0.05-3 ms late (docs/design.md
section 8); in lockstep it blocks until input or the next wall-clock deadline (``lockstep_poll_s``
polls first, off by default: see its note).
"""

from __future__ import annotations

import difflib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from plantsim.autopilot import ID_ATTITUDE, ID_HEARTBEAT, Autopilot, AutopilotConfig
from plantsim.dynamics import SimulationConfig
from plantsim.failsafe import ReceiverWindow, StickChange
from plantsim.link import (
    DEFAULT_CONNECT,
    FaultyLink,
    Link,
    LinkFaults,
    SerialLink,
    open_link,
    parse_connect,
)
from plantsim.models import model_label
from plantsim.pacing import DEFAULT_RESEND_AFTER_S, LockstepPacer, RealtimePacer
from plantsim.parameters import ParameterStore
from protocol.clock import ClockKind
from protocol.connection import serial_load
from protocol.errors import ConfigError
from protocol.mavlink import dialect
from protocol.params import DEFAULT_FIRMWARE, Firmware, param_specs
from protocol.signing import signing_timestamp

__all__ = ["ServerConfig", "RunSummary", "run", "describe", "check_params", "link_budget"]

#: Names one firmware has where the other has another (for the --param error message).
_RENAMED = {
    "SYSID_MYGCS": "MAV_GCS_SYSID",
    "SYSID_THISMAV": "MAV_SYSID",
    "MAV_GCS_SYSID": "SYSID_MYGCS",
    "MAV_SYSID": "SYSID_THISMAV",
}

_MAX_WAIT_S = 0.1  # longest single wait, so a stop request is noticed within this
_REALTIME_GRID_US = 1000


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
        blocking, since the peer's answer usually comes sooner than a sleeping wake-up. Off (0)
        by default: it bought one flight about 100 instead of 70 simulated s per wall s at 50 Hz,
        but spent most of the plant's CPU spinning, which on a 2-core machine is taken from the
        companion and from every other flight of a campaign.
    """

    connect: str = DEFAULT_CONNECT
    clock: ClockKind = ClockKind.REALTIME
    period_s: float = 0.02
    seed: int | None = None
    sim: SimulationConfig = field(default_factory=SimulationConfig)
    max_time_s: float | None = None
    resend_after_s: float = DEFAULT_RESEND_AFTER_S
    spin_s: float = 0.001
    lockstep_poll_s: float = 0.0
    signing_key: bytes | None = field(default=None, repr=False)  # never printed
    require_signing: bool = False
    baud: int | None = None
    firmware: Firmware = DEFAULT_FIRMWARE
    params: tuple[tuple[str, float], ...] = ()
    rc_receiver: bool = True
    rc_lost: tuple[ReceiverWindow, ...] = ()
    gcs: bool = True
    gcs_lost: tuple[ReceiverWindow, ...] = ()
    rc_schedule: tuple[StickChange, ...] = ()  # --rc-channel N=PWM@T
    link_faults: LinkFaults = field(default_factory=LinkFaults)  # --link-loss, --link-delay-ms, ...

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
        object.__setattr__(self, "firmware", Firmware(self.firmware))
        parse_connect(self.connect, self.baud)
        check_params(self.params, self.firmware)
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
    link_faults: dict[str, dict[str, int]] | None = None  # FaultyLink.counters()

    def line(self) -> str:
        faults = ""
        if self.link_faults is not None:
            up, down = self.link_faults["uplink"], self.link_faults["downlink"]
            faults = "".join(
                f", {name}: {d['lost']} of {d['offered']} lost, {d['corrupted']} corrupted, "
                f"{d['duplicated']} duplicated, {d['reordered']} reordered"
                for name, d in (("link in", up), ("link out", down))
            )
        return (
            f"plantsim: exit ({self.reason}): {self.steps} steps, {self.sim_time_s:.3f} s simulated in "
            f"{self.wall_time_s:.3f} s, frames in {self.frames_in} (rejected {self.rejected}), "
            f"frames out {self.frames_out}, overrides {self.overrides_accepted}, resends {self.resends}"
            + (f", signing: unsigned {self.unsigned_rejected} / bad {self.bad_signature} / replayed "
               f"{self.replay_rejected} rejected" if self.signing else "")
            + faults
        )


def check_params(params: tuple[tuple[str, float], ...], firmware: Firmware) -> None:
    """Raise ConfigError naming ``--param`` for a name ``firmware`` does not have or a bad value."""
    specs = param_specs(firmware)
    for name, _value in params:
        if name in specs:
            continue
        hint = ""
        other = _RENAMED.get(name)
        if other is not None and other in specs:
            hint = f"; ArduPilot {firmware.value} calls it {other}"
        else:
            close = difflib.get_close_matches(name, list(specs), n=1)
            if close:
                hint = f"; did you mean {close[0]}?"
        raise ConfigError(
            "--param", f"unknown parameter {name!r} for ArduPilot Plane {firmware.value}{hint}"
        )
    try:
        ParameterStore(dict(params), firmware)
    except ConfigError as exc:
        raise ConfigError("--param", str(exc)) from None


def link_budget(config: ServerConfig, attitude_hz: float = 50.0) -> list[str]:
    """Warnings when the plant's streams, or a companion's answers, do not fit a serial link.

    Downlink: the default streams (ATTITUDE at ``attitude_hz``, SERVO_OUTPUT_RAW 10 Hz, SYS_STATUS,
    SYSTEM_TIME and HEARTBEAT 1 Hz). Uplink: one RC_CHANNELS_OVERRIDE per ATTITUDE and a HEARTBEAT
    per second, what a companion flying at the ATTITUDE rate sends. More than 80 % of the line is
    reported (frames queue, then drop).
    """
    ep = parse_connect(config.connect, config.baud)
    if not ep.serial:
        return []
    signed = config.signing_key is not None
    d = dialect
    down = serial_load(
        ep.baud,
        {
            d.MAVLINK_MSG_ID_ATTITUDE: attitude_hz,
            d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
            d.MAVLINK_MSG_ID_RC_CHANNELS: 4.0,
            d.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            d.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
            ID_HEARTBEAT: 1.0,
        },
        signed=signed,
    )
    up = serial_load(
        ep.baud,
        {d.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: attitude_hz, ID_HEARTBEAT: 1.0},
        signed=signed,
    )
    out = []
    for what, load in (("plant to companion", down), ("companion to plant", up)):
        if not load.fits():
            out.append(
                f"plantsim: warning: {what} needs {load.needed_bytes_s:.0f} B/s at "
                f"{attitude_hz:g} Hz, {100 * load.fraction:.0f} % of what {ep.baud} baud carries "
                f"({load.capacity_bytes_s:.0f} B/s, 8N1): frames will queue and drop; use a "
                "faster --baud (and SERIALn_BAUD) or a lower rate"
            )
    return out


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
    if config.firmware is not DEFAULT_FIRMWARE:
        extras.append(f"ArduPilot {config.firmware.value}")
    if not config.rc_receiver:
        extras.append("no RC receiver")
    if not config.gcs:
        extras.append("no ground station")
    if config.link_faults.active:
        extras.append(config.link_faults.describe())
    tail = (", " + ", ".join(extras)) if extras else ""
    where = parse_connect(config.connect, config.baud).describe()
    return f"plantsim: {model_label(config.sim.model)}, {clock}, {where}{tail}"


def run(
    config: ServerConfig,
    *,
    stop: Callable[[], bool] = lambda: False,
    on_ready: Callable[[str], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    link: Link | SerialLink | FaultyLink | None = None,
    on_notice: Callable[[str], None] | None = None,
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
    on_notice
        Called with each warning line: a serial link too slow for the streams, a serial device
        lost or back.

    Raises
    ------
    ConfigError
        For a connection that cannot be opened (naming ``--connect``).
    """
    own_link = link is None
    link = open_link(config.connect, baud=config.baud) if link is None else link
    faults = config.link_faults
    if faults.active and not isinstance(link, FaultyLink):
        link = FaultyLink(link, faults, config.seed, clock)
    raw_link = link.inner if isinstance(link, FaultyLink) else link
    notice = on_notice if on_notice is not None else (lambda _line: None)
    for line in link_budget(config):
        notice(line)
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
                firmware=config.firmware,
                params=config.params,
                rc_receiver=config.rc_receiver,
                rc_lost=config.rc_lost,
                gcs=config.gcs,
                gcs_lost=config.gcs_lost,
                rc_schedule=config.rc_schedule,
            ),
            link_counters=link.codec.counters,
            unix_offset_s=time.time() - clock(),
        )
        if isinstance(link, FaultyLink):
            link.sim_time_s = lambda: ap.time_s  # --link-faults-from is simulated time
        max_us = None if config.max_time_s is None else int(round(config.max_time_s * 1e6))
        pacer: LockstepPacer | RealtimePacer
        if lockstep:
            resend = config.resend_after_s
            if faults.loss or faults.corrupt:
                # a lost ATTITUDE or override must not hold the pair for half a second each time:
                # resend once the answer is clearly overdue, plus margin: four times the worst one-way
                # delay, so that a copy crossing a late answer (the sample's and the copy's way down,
                # twice the answer's way up) comes before the companion takes it for news of a lost
                # answer (companion.pilot.copy_is_news); a round trip alone is twice
                resend = min(resend, 4.0 * faults.worst_delay_s + 0.03)
            pacer = LockstepPacer(ap, config.period_us, resend_after_s=resend, max_time_us=max_us)
        else:
            pacer = RealtimePacer(ap, max_time_us=max_us)
        spin = 0.0 if lockstep else config.spin_s
        serial_link = raw_link if isinstance(raw_link, SerialLink) else None  # looked at every loop
        serial = serial_link is not None
        attitude_iv = ap.sim_streams.interval_us(ID_ATTITUDE)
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
            if serial_link is not None:
                for line in serial_link.notices:
                    notice(line)
                serial_link.notices.clear()
                if serial_link.reopened:  # the device is back: say who we are at once
                    serial_link.reopened = False
                    link.send([ap.heartbeat()])
            if readable:
                frames = link.read()
                if frames:
                    link.send(pacer.on_frames(frames, now))
                    if serial and ap.sim_streams.interval_us(ID_ATTITUDE) != attitude_iv:
                        attitude_iv = ap.sim_streams.interval_us(ID_ATTITUDE)
                        if attitude_iv > 0:  # a companion asked for another rate: does it fit?
                            for line in link_budget(config, attitude_hz=1e6 / attitude_iv):
                                notice(line)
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
            link_faults=link.counters() if isinstance(link, FaultyLink) else None,
        )
    finally:
        if own_link:
            link.close()
