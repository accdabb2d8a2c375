"""The scheduler: the only part of the companion that reads the clock.

Realtime: deadline scheduling on the monotonic clock (deadline k = t0 + k T, never ``sleep(T)``): wait
in ``select`` on the link until shortly before the deadline, then spin, so wake-up lateness of the OS
does not become period error. Lockstep: one tick per ATTITUDE from the plant, no wall clock in the
control path.
"""

from __future__ import annotations

import json
import platform
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from typing import Any

import numpy as np

from companion.config import CompanionConfig
from companion.control_step import RollController
from companion.link import Link, Received
from companion.link_quality import LinkQuality
from companion.link_quality import describe as describe_quality
from companion.pilot import Pilot
from companion.recorder import Recorder
from companion.state import Mode
from companion.timing import Histogram, PhaseLock
from protocol import ids, topics
from protocol.clock import ClockKind
from protocol.serial_port import PortEventKind

__all__ = ["RunResult", "TimingStats", "run", "versions", "EXIT_NO_AUTOPILOT", "EXIT_PROTECTION", "EXIT_INCOMPLETE",
           "EXIT_REFUSED"]

# exit statuses of a run (2 is a bad option, from the CLI)
EXIT_NO_AUTOPILOT = 3  # no autopilot configured, or no engagement, within --connect-timeout
EXIT_PROTECTION = 4  # the envelope protection (or the re-engagement limit) released the channel
EXIT_INCOMPLETE = 5  # --duration passed since the first engagement without completing the flight
EXIT_REFUSED = 6  # the run ended refused: the autopilot would ignore or drop our overrides

_QUALITY_EVERY_S = 5.0  # a "link" event with the link quality so far, in the recording
_LOCKSTEP_GATHER_S = 0.05  # lockstep: records handed to the writer at most this often [s of wall time]


def versions() -> dict[str, str]:
    """Versions of the packages that decide the numbers, for the recording's metadata."""
    out = {"python": platform.python_version()}
    for pkg in ("rollpilot", "pymavlink", "control", "numpy", "scipy", "mcap"):
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


@dataclass
class TimingStats:
    """Per-tick timing figures, in fixed memory (histograms; exact values are in the recording)."""

    period_error: Histogram = field(default_factory=Histogram)  # |tick start - deadline|
    latency: Histogram = field(default_factory=Histogram)  # ATTITUDE receipt to override sent
    tick_cost: Histogram = field(default_factory=Histogram)  # tick start to override sent
    record_cost: Histogram = field(default_factory=Histogram)  # handing the tick's records over
    missed_deadlines: int = 0

    def summary(self) -> dict[str, Any]:
        return {
            "period_error": self.period_error.summary(),
            "latency": self.latency.summary(),
            "tick_cost": self.tick_cost.summary(),
            "record_cost": self.record_cost.summary(),
            "missed_deadlines": self.missed_deadlines,
            "resolution": "percentiles to about 6 % (log bins); max exact",
        }


@dataclass
class RunResult:
    exit_code: int
    reason: str
    pilot: Pilot
    timing: TimingStats
    link_counters: dict[str, int]
    recorder_stats: dict[str, Any] | None
    link_quality: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "exit_code": self.exit_code,
            "reason": self.reason,
            "final_mode": self.pilot.mode.value,
            "envelope": {**self.pilot.envelope.describe(), "peaks": self.pilot.envelope.peaks.as_dict(),
                         "breaches": [{"check": b.check.value, "reason": b.reason, "values": b.values}
                                      for b in self.pilot.breaches]},
            "model_check": self.pilot.model_check_summary(),
            "pilot": vars(self.pilot.counters),
            "timing": self.timing.summary(),
            "link": self.link_counters,
            "link_quality": self.link_quality,
            "recorder": self.recorder_stats,
        }


class _Runner:
    def __init__(
        self,
        config: CompanionConfig,
        link: Link,
        recorder: Recorder | None,
        stop: threading.Event,
        log: Callable[[str], None],
        controller: RollController | None = None,
    ) -> None:
        self.cfg = config
        self.link = link
        self.rec = recorder
        self.stop = stop
        self.log = log
        self.pilot = Pilot(config, controller)
        self.timing = TimingStats()
        self._t0 = time.monotonic()
        self._events_seen = 0
        self.bound_reached = False
        self._reported_rejects = 0
        self.quality = LinkQuality()
        self._next_quality_s = _QUALITY_EVERY_S

    # -- plumbing -------------------------------------------------------------------------------
    def now_s(self) -> float:
        return time.monotonic() - self._t0

    def send(self, msgs: list) -> int:
        t = time.time_ns()
        msgs = self.pilot.withhold(msgs)  # a dry run sends no override and no release
        for m in msgs:
            raw, t = self.link.send(m)
            if self.rec is not None:
                self.rec.tx(m, raw, t)
        return t

    def flush_events(self) -> None:
        evs = self.pilot.events
        if not evs:
            return
        t = time.time_ns()
        for kind, text, data in evs:
            self.log(f"companion: {kind}: {text}")
            if self.rec is not None:
                self.rec.event(kind, text, t, data)
        evs.clear()

    def take_input(self) -> bool:
        """Read and handle everything waiting; True if an ATTITUDE arrived."""
        got_attitude = False
        for r in self.link.poll():
            self._handle(r)
            if r.frame.ok and r.frame.msg is not None and r.frame.msg.get_type() == "ATTITUDE":
                got_attitude = True
        self.link_events()
        return got_attitude

    def link_events(self) -> None:
        """A serial device lost (the pilot releases and will configure afresh) or back."""
        for ev in self.link.events:
            if ev.kind is PortEventKind.LOST:
                out = self.pilot.link_lost(ev.text)
                if out:
                    self.send(out)
            elif ev.kind is PortEventKind.WAITING:
                self.pilot._event("link", ev.text, {"link": "waiting"})
            else:
                self.pilot._event("link", ev.text, {"link": "back"})
        self.link.events.clear()

    def _handle(self, r: Received) -> None:
        if self.rec is not None:
            self.rec.rx(r.frame, r.log_time_ns)
        if not r.frame.ok or r.frame.msg is None:
            return
        self.quality.on_frame(r.frame.msg)
        replies = self.pilot.on_message(r.frame.msg, self.now_s(), r.mono_ns)
        if replies:
            self.send(replies)

    def quality_dict(self) -> dict[str, Any]:
        """Sequence statistics per sender with the codec's rejections (:mod:`companion.link_quality`)."""
        return self.quality.as_dict(self.link.codec.counters.as_dict())

    def commit(self) -> None:
        if self.rec is not None:
            self.rec.commit()

    def housekeeping(self) -> None:
        self.link_events()
        out = self.pilot.housekeeping(self.now_s())
        if out:
            self.send(out)
        self.flush_events()
        self.commit()
        now = self.now_s()
        if self.rec is not None and now >= self._next_quality_s:
            self._next_quality_s = now + _QUALITY_EVERY_S
            q = self.quality_dict()
            self.rec.event("link", f"link quality: {describe_quality(q)}", time.time_ns(), q)
        rej = self.link.codec.counters.rejected
        if rej and rej != self._reported_rejects and self.pilot.counters.ticks % 500 == 0:
            self._reported_rejects = rej
            if self.rec is not None:
                self.rec.event("input", f"{rej} rejected input frames so far", time.time_ns(),
                               self.link.codec.counters.as_dict())

    def do_tick(self, tick_start_mono_ns: int, period_error_ns: int | None) -> int | None | bool:
        """One tick; returns how long its sample had waited [ns], None if it had no new one, False if idle."""
        res = self.pilot.tick(self.now_s(), period_error_ns=period_error_ns, missed=self.timing.missed_deadlines)
        if not res.send:
            return False
        t_send_wall = self.send(res.send)
        sent_mono = time.monotonic_ns()
        self.pilot.answered(sent_mono)
        self.timing.tick_cost.add(sent_mono - tick_start_mono_ns)
        if res.record is not None:
            a = self.pilot.attitude
            lat = sent_mono - a.received_mono_ns if (a is not None and a.received_mono_ns) else None
            # a step on a new sample; one on the held sample (none came since the last tick) has no
            # sense-to-send latency of its own, and its sample's age is no news for the phase lock,
            # which would otherwise read it as a sample that waited long and pull every deadline earlier
            # (behind a jittered, lossy link the loop ran at 52 Hz for 50)
            fresh = bool(res.record.get("stepped")) and res.record.get("stale_ticks", 0) == 0
            if fresh and lat is not None:
                self.timing.latency.add(lat)
            res.record["latency_ns"] = lat
            if period_error_ns is not None:
                self.timing.period_error.add(period_error_ns)
            if self.rec is not None:
                t0 = time.perf_counter_ns()
                pub = (a.time_boot_ms * 1_000_000) if a is not None else t_send_wall
                self.rec.control(res.record, t_send_wall, pub)
                self.rec.commit()
                self.timing.record_cost.add(time.perf_counter_ns() - t0)
            a = self.pilot.attitude
            if fresh and a is not None and a.received_mono_ns:
                return tick_start_mono_ns - a.received_mono_ns
            return None
        return False

    def finish(self, reason: str) -> str:
        out = self.pilot.stop()
        if out:
            self.send(out)
        self.flush_events()
        return reason

    def signing_mismatch(self) -> str | None:
        """What the link refused for its signature, when nothing was accepted from an autopilot: the
        usual sign of a wrong key (or of signing on one side only); None when signing refused nothing."""
        c = self.link.codec.counters
        parts = []
        if c.bad_signature:
            parts.append(f"{c.bad_signature} frames signed with another key (is --signing-key-* the autopilot's?)")
        if c.unsigned_rejected:
            parts.append(f"{c.unsigned_rejected} unsigned frames refused (--require-signing; the autopilot does not sign)")
        if c.replay_rejected:
            parts.append(f"{c.replay_rejected} frames refused as replays")
        return "; ".join(parts) if parts else None

    def check_connect_timeout(self) -> str | None:
        """The run's bounds: --connect-timeout before the first engagement, --duration after it."""
        now = self.now_s()
        p = self.pilot
        if self.cfg.connect_timeout_s > 0 and p.first_engaged_s is None and now > self.cfg.connect_timeout_s:
            if p.mode is Mode.REFUSED:
                return "refused: " + "; ".join(r.text() for r in p.refused)
            if p.mode in (Mode.CONNECTING, Mode.CONFIGURING):
                if not self.link.connected and self.link.port is not None:
                    return (f"no autopilot configured within {self.cfg.connect_timeout_s:g} s: serial device "
                            f"{self.link.connection.device} never appeared (or is gone)")
                if (why := self.signing_mismatch()) is not None:
                    return f"signature mismatch: {why} within {self.cfg.connect_timeout_s:g} s on {self.cfg.connect}"
                return f"no autopilot configured within {self.cfg.connect_timeout_s:g} s on {self.cfg.connect}"
            return (f"no engagement within --connect-timeout {self.cfg.connect_timeout_s:g} s "
                    f"(autopilot mode {p.custom_mode}, MANUAL is {ids.PlaneMode.MANUAL.value}; or no fresh ATTITUDE)")
        since = p.since_first_engagement_s(now)
        # one period of grace: the tick that completes the flight comes first
        if self.cfg.duration_s > 0 and since is not None and since >= self.cfg.duration_s + self.cfg.period_s:
            if p.mode is Mode.ENGAGED:
                # flying at the end, after a failsafe it recovered from (the reference had paused
                # through it): the flight is complete, its last seconds cut by the bound
                return (f"duration reached ({self.cfg.duration_s:g} s since the first engagement, "
                        f"{p.counters.stale_events} failsafes recovered)")
            self.bound_reached = True
            return (f"--duration {self.cfg.duration_s:g} s passed since the first engagement without completing "
                    f"the flight (mode {p.mode.value}, {p.counters.stale_events} failsafes, "
                    f"{p.counters.protection_trips} protection trips)")
        return None

    # -- schedulers -----------------------------------------------------------------------------
    def run_realtime(self) -> str:
        period_ns = int(round(1e9 / self.cfg.rate_hz))
        spin_ns = int(self.cfg.spin_s * 1e9)
        lock = PhaseLock(period_ns) if self.cfg.phase_lock else None
        t0 = time.monotonic_ns()
        deadline = t0 + period_ns
        while not self.stop.is_set():
            # wait for the deadline, serving input meanwhile
            while True:
                now = time.monotonic_ns()
                remaining = deadline - now
                if remaining <= spin_ns:
                    break
                if self.link.wait_readable((remaining - spin_ns) / 1e9):
                    self.take_input()
                self.housekeeping()
                if self.stop.is_set():
                    return self.finish("stopped by signal")
            while time.monotonic_ns() < deadline:
                pass
            start = time.monotonic_ns()
            self.take_input()
            waited = self.do_tick(start, start - deadline)
            if self.pilot.finished:
                return self.finish("duration reached")
            why = self.check_connect_timeout()
            if why:
                return self.finish(why)
            deadline += period_ns
            if lock is not None and waited is not False:
                deadline += lock.update(waited)
            now = time.monotonic_ns()
            if now > deadline:  # we overran one or more whole periods: skip them, keep the phase
                skipped = (now - deadline) // period_ns + 1
                self.timing.missed_deadlines += int(skipped)
                deadline += int(skipped) * period_ns
        return self.finish("stopped by signal")

    def run_lockstep(self) -> str:
        while not self.stop.is_set():
            got = False
            if self.link.wait_readable(0.05):
                got = self.take_input()
            was_engaged = self.pilot.mode is Mode.ENGAGED
            self.housekeeping()
            just_engaged = not was_engaged and self.pilot.mode is Mode.ENGAGED
            if (got or just_engaged) and self.pilot.mode in (Mode.ENGAGED, Mode.PROTECTED, Mode.STANDBY):
                self.do_tick(time.monotonic_ns(), None)
            if self.pilot.finished:
                return self.finish("duration reached")
            why = self.check_connect_timeout()
            if why:
                return self.finish(why)
        return self.finish("stopped by signal")


def run(
    config: CompanionConfig,
    *,
    stop: threading.Event | None = None,
    log: Callable[[str], None] | None = None,
    link: Link | None = None,
    controller: RollController | None = None,
) -> RunResult:
    """Open the link (and the recording), fly until the duration ends or ``stop`` is set, release.

    ``controller`` is the one the CLI built (and so validated) at start-up; by default it is
    built from ``config``.
    """
    stop = stop or threading.Event()
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    link = link or Link(config.connect, config.sysid, config.compid, config.baud)
    # realtime: never block the loop (a full pipe drops and counts); lockstep: the plant waits for
    # us, so the recording is lossless, handed to the writer every 50 ms of wall time (1.5 s of
    # flight at lockstep's pace) rather than every tick
    lockstep = config.clock is ClockKind.LOCKSTEP
    recorder = (
        Recorder(config.record, drop_when_busy=not lockstep, max_bytes=config.record_max_bytes,
                 live=config.live, gather=True, gather_s=_LOCKSTEP_GATHER_S if lockstep else 0.0)
        if config.record
        else None
    )
    if recorder is not None and recorder.stats.live_url:
        log(f"companion: live view on {recorder.stats.live_url} (Foxglove: Open connection > Foxglove WebSocket; "
            "layout docs/foxglove/rollpilot-layout.json)")
    runner = _Runner(config, link, recorder, stop, log, controller)
    if recorder is not None:
        recorder.metadata(topics.CONFIG_METADATA, {
            "config": json.dumps(config.as_json_dict()),
            "versions": json.dumps(versions()),
            "mavlink": "2.0",
            "gcs_sysid": str(config.sysid),
            "signing": "on" if link.codec.signing else "off",  # never the key
        })
        recorder.metadata(topics.CONTROLLER_METADATA, {
            "describe": json.dumps(runner.pilot.controller.describe(), default=_np_default),
        })
    code = 0
    try:
        if config.clock is ClockKind.LOCKSTEP:
            reason = runner.run_lockstep()
        else:
            reason = runner.run_realtime()
        if reason.startswith(("no autopilot", "no engagement", "signature mismatch")):
            code = EXIT_NO_AUTOPILOT
        elif runner.pilot.refused and runner.pilot.state.history and \
                runner.pilot.state.history[-1][0] is Mode.REFUSED:
            code = EXIT_REFUSED  # stopped (signal, timeout) while refused
        elif runner.bound_reached:
            code = EXIT_INCOMPLETE
    except KeyboardInterrupt:
        reason = runner.finish("interrupted")
    finally:
        if runner.pilot.counters.protection_trips and code != EXIT_NO_AUTOPILOT:
            code = EXIT_PROTECTION
        link_counters = link.codec.counters.as_dict()
        quality = runner.quality_dict()
        rstats = None
        if recorder is not None:
            recorder.event("link", f"link quality: {describe_quality(quality)}", time.time_ns(), quality)
            recorder.event("summary", reason, time.time_ns(), {
                "pilot": vars(runner.pilot.counters), "timing": runner.timing.summary(), "link": link_counters,
                "model_check": runner.pilot.model_check_summary(),
                "link_quality": quality,
                "exit_code": code, "envelope": {**runner.pilot.envelope.describe(),
                                                "peaks": runner.pilot.envelope.peaks.as_dict(),
                                                "breaches": [{"check": b.check.value, "reason": b.reason,
                                                              "values": b.values} for b in runner.pilot.breaches]},
            })
            recorder.close()
            s = recorder.stats
            rstats = {k: v for k, v in vars(s).items() if k != "topics"}
            rstats["topics"] = dict(s.topics)
            rstats["path"] = config.record
        link.close()
    return RunResult(code, reason, runner.pilot, runner.timing, link_counters, rstats, quality)


def _np_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
