"""The companion's logic between the wire and the controller, with no sockets and no clock.

``Pilot.on_message`` takes what the autopilot sent, ``Pilot.tick`` runs one control step and
``Pilot.housekeeping`` does what is due by time (heartbeat, retries, staleness). Each returns the
messages to send; the scheduler (companion.loop) owns the clock and the link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.config import ClockKind, CompanionConfig
from companion.controller import DiscreteController, build_controller
from companion.handshake import Handshake, RcConfig
from companion.references import ReferenceKind, reference_rad
from companion.state import OWNS_CHANNEL, EngagementState, Event, Mode
from protocol import ids
from protocol.errors import ProtocolError
from protocol.mavlink import MAVLinkMessage, dialect

__all__ = ["Pilot", "TickResult", "Attitude", "PilotCounters"]

_HEARTBEAT_PERIOD_S = 1.0


@dataclass(frozen=True)
class Attitude:
    """The newest ATTITUDE sample and when it arrived (scheduler time [s])."""

    time_boot_ms: int
    roll_rad: float
    rollspeed_rad_s: float
    received_s: float
    received_mono_ns: int


@dataclass
class PilotCounters:
    attitude_rx: int = 0  # valid ATTITUDE frames received (from any system, engaged or not)
    attitude_invalid: int = 0  # non-finite or out-of-range roll: treated as missing
    attitude_repeats: int = 0  # same time_boot_ms again (lockstep re-send)
    heartbeats_rx: int = 0
    foreign_rx: int = 0  # messages from systems other than our autopilot
    ticks: int = 0
    controller_steps: int = 0
    held_ticks: int = 0  # ticks that repeated the last command for want of a new sample
    stale_events: int = 0
    engagements: int = 0
    releases: int = 0


@dataclass
class TickResult:
    send: list[MAVLinkMessage] = field(default_factory=list)
    record: dict[str, Any] | None = None


class Pilot:
    """Engagement, safety and one control step per tick.

    Parameters
    ----------
    config
        The run configuration.
    controller
        Optional prebuilt controller (default: built from ``config`` at ``config.period_s``).
    """

    def __init__(self, config: CompanionConfig, controller: DiscreteController | None = None) -> None:
        self.config = config
        self.state = EngagementState()
        self.counters = PilotCounters()
        if controller is None:
            controller = build_controller(config.controller_spec(), config.period_s, u_limit_rad=config.aileron_limit_rad)
        self.controller = controller
        self.reference_kind = ReferenceKind(config.reference)
        self.target_system: int | None = config.target_sysid
        self.target_component: int = ids.AUTOPILOT_COMPID
        self.custom_mode: int | None = None
        self.last_heartbeat_s: float | None = None
        self.attitude: Attitude | None = None
        self.rc: RcConfig | None = None
        self.handshake: Handshake | None = None
        self.servo_pwm: dict[int, int] = {}
        self.events: list[tuple[str, str]] = []  # (kind, text) for the recording and the console
        self._next_heartbeat_s = -math.inf
        self._engage_t_s: float | None = None  # loop time of the first engagement (reference origin)
        self._engaged_at_s: float | None = None
        self._last_stepped_ms: int | None = None
        self._last_pwm: int | None = None
        self._last_record: dict[str, Any] | None = None
        self._stale_ticks = 0
        self._heartbeat_lost = False
        self._t_rel_last = 0.0
        self._resume = False
        self.finished = False

    # -- helpers --------------------------------------------------------------------------------
    def _event(self, kind: str, text: str) -> None:
        self.events.append((kind, text))

    def _fire(self, event: Event) -> bool:
        before = self.state.mode
        if not self.state.fire_if(event):
            return False
        after = self.state.mode
        self._event("mode", f"{before.value} -> {after.value} on {event.value}")
        return True

    def _override(self, roll_value: int) -> MAVLinkMessage:
        assert self.rc is not None and self.target_system is not None
        chans = [ids.RC_IGNORE] * ids.RC_CHANNELS_ALL
        chans[self.rc.roll_channel - 1] = roll_value
        return dialect.MAVLink_rc_channels_override_message(self.target_system, self.target_component, *chans)

    def _release(self) -> MAVLinkMessage:
        assert self.rc is not None
        value = ids.RC_RELEASE if self.rc.roll_channel <= ids.RC_CHANNELS_LOW else ids.RC_RELEASE_HIGH
        self.counters.releases += 1
        self._last_pwm = None
        return self._override(value)

    def heartbeat(self) -> MAVLinkMessage:
        return dialect.MAVLink_heartbeat_message(
            dialect.MAV_TYPE_ONBOARD_CONTROLLER, dialect.MAV_AUTOPILOT_INVALID, 0, 0, dialect.MAV_STATE_ACTIVE, 3
        )

    @property
    def mode(self) -> Mode:
        return self.state.mode

    def _attitude_fresh(self, now_s: float) -> bool:
        a = self.attitude
        return a is not None and now_s - a.received_s <= self.config.effective_stale_timeout_s

    # -- input ----------------------------------------------------------------------------------
    def on_message(self, msg: MAVLinkMessage, now_s: float, mono_ns: int = 0) -> list[MAVLinkMessage]:
        """Take one valid message from the link; return what to send in answer."""
        name = msg.get_type()
        src = msg.get_srcSystem()
        if name == "ATTITUDE":
            self.counters.attitude_rx += 1  # every valid ATTITUDE frame, whoever sent it, whenever
        if name == "HEARTBEAT":
            if msg.autopilot == dialect.MAV_AUTOPILOT_INVALID or msg.type == dialect.MAV_TYPE_GCS:
                return []
            if self.target_system is None:
                self.target_system = src
            if src != self.target_system:
                self.counters.foreign_rx += 1
                return []
            self.target_component = msg.get_srcComponent()
            self.counters.heartbeats_rx += 1
            self.last_heartbeat_s = now_s
            self.custom_mode = int(msg.custom_mode)
            out: list[MAVLinkMessage] = []
            back = self._heartbeat_lost
            self._heartbeat_lost = False
            if back:
                self._event("link", "autopilot heartbeat is back")
            if self._fire(Event.HEARTBEAT) or (back and self._fire(Event.LINK_BACK)):
                self.handshake = Handshake(
                    self.target_system, self.target_component, int(round(1e6 / self.config.rate_hz))
                )
                out += self.handshake.poll(now_s)
            if self.custom_mode != ids.PlaneMode.MANUAL:
                if self._fire(Event.MODE_LEFT):
                    out.append(self._release())
            return out
        if self.target_system is None or src != self.target_system:
            self.counters.foreign_rx += 1
            return []
        if name == "ATTITUDE":
            roll = float(msg.roll)
            if not math.isfinite(roll) or abs(roll) > math.pi or not math.isfinite(float(msg.rollspeed)):
                self.counters.attitude_invalid += 1
                return []
            if self.attitude is not None and msg.time_boot_ms == self.attitude.time_boot_ms:
                self.counters.attitude_repeats += 1
            self.attitude = Attitude(int(msg.time_boot_ms), roll, float(msg.rollspeed), now_s, mono_ns)
            return []
        if name == "SERVO_OUTPUT_RAW":
            self.servo_pwm = {i: getattr(msg, f"servo{i}_raw") for i in range(1, 9)}
            return []
        if self.handshake is not None and self.state.mode is Mode.CONFIGURING:
            out = self.handshake.on_message(msg, now_s)
            self._check_handshake()
            return out
        return []

    def _check_handshake(self) -> None:
        hs = self.handshake
        if hs is None:
            return
        for w in hs.warnings:
            self._event("warning", w)
        hs.warnings.clear()
        if hs.failed:
            self._event("error", f"configuration failed: {hs.failed}")
            self._fire(Event.CONFIG_FAILED)
            return
        if hs.done:
            try:
                self.rc = hs.result()
            except ProtocolError as exc:
                self._event("error", f"autopilot RC parameters unusable: {exc}")
                self._fire(Event.CONFIG_FAILED)
                return
            self._event(
                "config",
                f"aileron on RC{self.rc.roll_channel} "
                f"{self.rc.rc_map.min_pwm}/{self.rc.rc_map.trim_pwm}/{self.rc.rc_map.max_pwm}"
                f"{' reversed' if self.rc.rc_map.reversed else ''}",
            )
            self._fire(Event.CONFIGURED)

    # -- time -----------------------------------------------------------------------------------
    def housekeeping(self, now_s: float) -> list[MAVLinkMessage]:
        """Heartbeat, handshake retries, staleness and engagement; call often."""
        out: list[MAVLinkMessage] = []
        if now_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = now_s + _HEARTBEAT_PERIOD_S
            out.append(self.heartbeat())
        mode = self.state.mode
        if mode is Mode.STOPPED:
            return out
        hb_stale = self.last_heartbeat_s is None or now_s - self.last_heartbeat_s > self.config.heartbeat_timeout_s
        if mode is Mode.CONFIGURING and self.handshake is not None:
            out += self.handshake.poll(now_s)
            self._check_handshake()
        if hb_stale and self.last_heartbeat_s is not None and not self._heartbeat_lost:
            self._heartbeat_lost = True
            self.counters.stale_events += 1
            owned = self.state.mode in OWNS_CHANNEL
            self._event("failsafe" if owned else "link",
                        f"autopilot heartbeat older than {self.config.heartbeat_timeout_s:g} s"
                        + ("; aileron released" if owned else ""))
            self._fire(Event.HEARTBEAT_LOST)
            if owned:
                out.append(self._release())
            return out
        if self.state.mode is Mode.ENGAGED and not self._attitude_fresh(now_s):
            self.counters.stale_events += 1
            self._event("failsafe", f"no ATTITUDE for {self.config.effective_stale_timeout_s:g} s; aileron released")
            self._fire(Event.ATTITUDE_STALE)
            out.append(self._release())
            return out
        if (
            self.state.mode in (Mode.STANDBY, Mode.FAILSAFE)
            and not hb_stale
            and self.custom_mode == ids.PlaneMode.MANUAL
            and self._attitude_fresh(now_s)
            and self.rc is not None
        ):
            self._engage(now_s)
        return out

    def _engage(self, now_s: float) -> None:
        self._fire(Event.ENGAGE_OK)
        self.counters.engagements += 1
        u0 = 0.0
        if self.rc is not None and self.rc.roll_channel in self.servo_pwm:
            u0 = self.rc.rc_map.norm_from_pwm(self.servo_pwm[self.rc.roll_channel]) * self.config.aileron_limit_rad
        self.controller.reset(u0)
        self._resume = self.counters.engagements > 1
        self._last_stepped_ms = None
        self._stale_ticks = 0
        self._engaged_at_s = now_s

    def stop(self) -> list[MAVLinkMessage]:
        """Exit: release the channel if we hold it."""
        owned = self.state.mode in OWNS_CHANNEL
        self._fire(Event.STOP)
        return [self._release()] if owned and self.rc is not None else []

    # -- control --------------------------------------------------------------------------------
    def loop_time_s(self, now_s: float) -> float:
        """The controller's time: vehicle time in lockstep, scheduler time in realtime."""
        if self.config.clock is ClockKind.LOCKSTEP and self.attitude is not None:
            return self.attitude.time_boot_ms / 1000.0
        return now_s

    def _reference(self, t_rel_s: float) -> float:
        """The reference at a time since engage: the plan's, or the shape's [rad]."""
        plan = self.config.reference_plan
        if plan is not None:
            return plan.at(t_rel_s)
        return reference_rad(
            self.reference_kind, t_rel_s, self.config.amplitude_rad,
            start_s=self.config.reference_start_s, bank_limit_rad=self.config.bank_limit_rad,
        )

    def tick(self, now_s: float, *, period_error_ns: int | None = None, missed: int = 0) -> TickResult:
        """One control step if engaged: newest ATTITUDE -> controller -> override."""
        res = TickResult()
        if self.state.mode is not Mode.ENGAGED or self.attitude is None or self.rc is None:
            return res
        a = self.attitude
        t = self.loop_time_s(now_s)
        if self._engage_t_s is None:
            self._engage_t_s = t
        elif self._resume:
            # re-engaged after a failsafe: the reference goes on from where it stopped (the vehicle
            # clock may have jumped, e.g. a restarted autopilot's time_boot_ms starts again at 0)
            self._engage_t_s = t - self._t_rel_last
        self._resume = False
        t_rel = t - self._engage_t_s
        self._t_rel_last = t_rel
        if self.config.duration_s > 0 and t_rel >= self.config.duration_s:
            res.send += self.stop()
            self.finished = True
            return res
        new_sample = a.time_boot_ms != self._last_stepped_ms
        self.counters.ticks += 1
        if new_sample or self._last_pwm is None:
            self._stale_ticks = 0
            r = self._reference(t_rel)
            lead = self.controller.lead_s  # a previewing controller also reads the reference ahead
            step = (self.controller.step(r, a.roll_rad, self._reference(t_rel + lead)) if lead > 0.0
                    else self.controller.step(r, a.roll_rad))
            self.counters.controller_steps += 1
            self._last_stepped_ms = a.time_boot_ms
            u_norm = step.u_rad / self.config.aileron_limit_rad
            pwm = self.rc.rc_map.pwm_from_norm(u_norm)
            self._last_pwm = pwm
            rec = {
                "tick": self.counters.ticks,
                "t_s": t_rel,
                "mode": self.state.mode.value,
                "reference_rad": r,
                "roll_rad": a.roll_rad,
                "augmented_rad": step.augmented_rad,
                "error_rad": step.error_rad,
                "terms": dict(step.terms),
                "aileron_rad": step.u_rad,
                "aileron_deg": math.degrees(step.u_rad),
                "aileron_unsat_rad": step.u_unsat_rad,
                "aileron_pwm": pwm,
                "saturated": step.u_rad != step.u_unsat_rad,
                "attitude_time_boot_ms": a.time_boot_ms,
                "stepped": True,
                "stale_ticks": 0,
            }
        else:
            # no new sample: hold the last command, do not step the controller
            self._stale_ticks += 1
            self.counters.held_ticks += 1
            pwm = self._last_pwm
            base = self._last_record or {}
            rec = {**base, "tick": self.counters.ticks, "t_s": t_rel, "stepped": False, "stale_ticks": self._stale_ticks}
            if self.config.clock is ClockKind.REALTIME and self._stale_ticks >= self.config.stale_ticks:
                rec["stale"] = True
        rec["period_error_ns"] = period_error_ns
        rec["missed_deadlines"] = missed
        self._last_record = rec
        res.send.append(self._override(pwm))
        res.record = rec
        return res
