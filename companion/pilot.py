"""The companion's logic between the wire and the controller, with no sockets and no clock.

``Pilot.on_message`` takes what the autopilot sent, ``Pilot.tick`` runs one control step and
``Pilot.housekeeping`` does what is due by time (retries, staleness, consent). Each returns the
messages to send; the scheduler (companion.loop) owns the clock and the link.

Heartbeat policy: the companion sends no HEARTBEAT. ArduPilot counts a HEARTBEAT from a ground
station id as the ground station being there (FS_GCS_ENABL), and the companion must use such an id
for its overrides to count, so its heartbeats would hide a lost ground station. Until the autopilot
has been heard, a PARAM_REQUEST_READ of the ground station id parameters goes out once a second
instead (needed anyway, and not ground station traffic for the failsafe), so that a link on which we
must speak first (udpout) is announced. While engaged the overrides themselves count as ground
station traffic; ``--gcs-timeout`` (companion.consent.GcsWatch) releases when the real ground
station's heartbeats stop, so the autopilot's GCS failsafe can act.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.airspeed import MIN_AIRSPEED_M_S, airspeed_scale, scaled_step
from companion.config import CompanionConfig
from companion.consent import EngageSwitch, GcsWatch
from companion.control_step import ControlStep, RollController
from companion.controller import build_controller
from companion.design.models import roll_model
from companion.envelope import Breach, Envelope, tracking_time_s
from companion.excitation import ExcitationController
from companion.handshake import Handshake, RcConfig, Refusal
from companion.model_check import ModelCheck, expected_settling_s
from companion.output import command_message, release_message
from companion.references import ReferenceKind, reference_function
from companion.state import OWNS_CHANNEL, EngagementState, Event, Mode
from protocol import ids
from protocol.clock import ClockKind
from protocol.errors import ProtocolError
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.recording import MODE_EVENT, ControlRecord, mode_change

__all__ = ["Pilot", "TickResult", "Attitude", "PilotCounters", "copy_is_news"]

_HELLO_PERIOD_S = 1.0  # until the autopilot is heard: one parameter read a second announces us
_RECHECK_S = 5.0  # refused: re-read the offending parameters this often
_RC_CHANNELS_INTERVAL_US = 50_000  # with --engage-channel: RC_CHANNELS at 20 Hz
_OVERRIDE_NAMES = ("RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL")
_LATE_MS = 500  # an ATTITUDE at most this much older than the one held is late, not a restart


@dataclass(frozen=True)
class Attitude:
    """The newest ATTITUDE sample and when it arrived (scheduler time [s])."""

    time_boot_ms: int
    roll_rad: float
    rollspeed_rad_s: float
    received_s: float
    received_mono_ns: int


def copy_is_news(answered_ns: int | None, answered_rx_ns: int, copy_rx_ns: int) -> bool:
    """Whether a copy of the ATTITUDE in hand (lockstep: the plant sends it again after silence)
    says that our answer to it was lost, so that the answer is sent again.

    ``answered_ns`` is when our last answer went out (None: none yet), ``answered_rx_ns`` when the
    ATTITUDE (or copy) it answered had come, ``copy_rx_ns`` when this copy came (one monotonic
    clock). It is news only if the answer went out in the first half of the time from what it
    answered to this copy. Copies that waited to be read, or were on their way, while we answered
    late crossed the answer: answering them again would reach the plant after its next ATTITUDE,
    and the plant, which cannot tell two equal overrides apart, would step on it, past a sample we
    never saw. A late answer that was lost is answered again about as late after the copies go on
    coming; a plant that takes longer than that to read an answer is what this cannot tell.
    """
    return answered_ns is None or 2 * answered_ns < answered_rx_ns + copy_rx_ns


@dataclass
class PilotCounters:
    attitude_rx: int = 0  # valid ATTITUDE frames received (from any system, engaged or not)
    attitude_invalid: int = 0  # wild values: non-finite or out-of-range roll or rate (treated as missing)
    attitude_repeats: int = 0  # same time_boot_ms again (lockstep re-send)
    attitude_crossed: int = 0  # of them, copies that crossed our late answer: not answered again
    attitude_late: int = 0  # older than the sample already held (overtaken on the link): ignored
    heartbeats_rx: int = 0
    foreign_rx: int = 0  # messages from systems other than our autopilot
    ticks: int = 0
    controller_steps: int = 0
    held_ticks: int = 0  # ticks without a new sample (realtime: stepped on the held one; lockstep: command repeated)
    stale_events: int = 0
    engagements: int = 0
    reengagements: int = 0  # automatic ones, after a link failsafe
    releases: int = 0
    protection_trips: int = 0  # releases by the envelope or the re-engagement limit
    consent_releases: int = 0  # releases because the engage switch dropped or the ground station went silent
    link_losses: int = 0  # the serial device went away
    refusals: int = 0  # configurations refused (the autopilot would ignore or drop overrides)
    dry_run_withheld: int = 0  # dry run: overrides and releases computed and not sent


@dataclass
class TickResult:
    send: list[MAVLinkMessage] = field(default_factory=list)
    record: ControlRecord | None = None


class Pilot:
    """Engagement, safety and one control step per tick.

    Parameters
    ----------
    config
        The run configuration.
    controller
        Optional prebuilt controller (default: built from ``config`` at ``config.period_s``).
    """

    _t_rel_last: float  # the last tick's time since the engagement [s]
    _tick_now_s: float  # the last tick's scheduler time [s]

    def __init__(self, config: CompanionConfig, controller: RollController | None = None) -> None:
        self.config = config
        self.state = EngagementState()
        self.counters = PilotCounters()
        self.excitation = config.excitation  # --excite: flown in place of the controller while engaged
        if self.excitation is not None:
            # open loop about the aileron at the first engagement, on the reference's clock
            controller = ExcitationController(self.excitation, config.aileron_limit_rad, config.period_s,
                                              start_s=config.reference_start_s, clock=lambda: self._t_rel_last)
        elif controller is None:
            controller = build_controller(config.controller_spec(), config.period_s, u_limit_rad=config.aileron_limit_rad)
        self.controller = controller
        if config.clock is ClockKind.LOCKSTEP and hasattr(controller, "synchronous"):
            # lockstep: a planning controller waits for each plan at its start tick (deterministic;
            # the plant waits for us anyway), as a realtime flight does when every solve is on time
            controller.synchronous = True
        if config.clock is ClockKind.REALTIME and hasattr(controller, "clock"):
            # realtime: a controller that runs a model in time (plan) reads each tick's scheduler
            # time, so that its model keeps to the aircraft's when the loop's period drifts
            controller.clock = lambda: self._tick_now_s
        self._tick_now_s = 0.0
        self.reference_kind = ReferenceKind(config.reference)
        self._reference_at = reference_function(self.reference_kind, config.amplitude_rad, config.reference_start_s,
                                                config.bank_limit_rad, config.reference_plan)
        self.target_system: int | None = config.target_sysid
        self.target_component: int = ids.AUTOPILOT_COMPID
        self.custom_mode: int | None = None
        self.last_heartbeat_s: float | None = None
        self.attitude: Attitude | None = None
        self.rc: RcConfig | None = None
        self.handshake: Handshake | None = None
        self.servo_pwm: dict[int, int] = {}
        self.events: list[tuple[str, str, dict[str, Any]]] = []  # (kind, text, data): recording and console
        sign, inv_dc = _plant_dc(config.model)
        self.envelope = Envelope(config.envelope_limits, plant_sign=sign, plant_inv_dc_gain=inv_dc)
        self.expected_settling_s: float | None = None  # the designed loop's, on its model (5 % band)
        self.model_check: ModelCheck | None = None  # in use from the engagement after it is built
        self._built_check: ModelCheck | None = None
        self._tracking_s = math.inf
        self._check_thread: Any = None  # realtime: builds the model check, started once configured
        self._start_model_check(config, self.controller)
        self._predicted: float | None = None  # the model check's roll for the last stepped tick
        self.airspeed_m_s: float | None = None  # VFR_HUD's, the newest
        self._scale = 1.0  # the airspeed scale of the last stepped tick
        self._airspeed_missing_said = False
        self.breaches: list[Breach] = []
        self.first_engaged_s: float | None = None  # scheduler time of the first engagement (bounds the run)
        self._auto_reengagements = 0  # since the last explicit engagement
        self._after_failsafe = False  # a link failsafe since the last mode change: engaging is automatic
        self._last_wild: tuple[float, str] | None = None  # (scheduler time, what) of the newest wild ATTITUDE
        self._wild_reported = False
        self._first_engaged_loop_s = 0.0
        self._engaged_loop_s = 0.0
        self._bound_s = 0.0  # lockstep: time since the first engagement, accumulated (see since_first_engagement_s)
        self._bound_mark: tuple[float, float] | None = None  # (scheduler, vehicle) time of the last update
        self._protected_stepped_ms: int | None = None
        self._repeat_unanswered = False  # lockstep: the plant sent an ATTITUDE again (our answer was lost)
        self._answered_mono_ns: int | None = None  # when the last tick's answer went out (the loop says)
        self._answered_rx_ns = 0  # when the ATTITUDE (or copy) that answer answered had come
        self._next_hello_s = -math.inf
        self.refused: list[Refusal] = []
        self._refused_texts: tuple[str, ...] = ()
        self._next_recheck_s = math.inf
        self.switch = (EngageSwitch(config.engage_channel, config.engage_threshold_pwm)
                       if config.engage_channel is not None else None)
        self.gcs_watch = (GcsWatch(config.gcs_timeout_s, (config.sysid, config.compid))
                          if config.gcs_timeout_s > 0 else None)
        self._gcs_lost_said = False
        self._dry_breaches: set[str] = set()  # dry run: envelope checks that would have tripped
        self._consent_said: str | None = None  # the last "waiting for consent" reason logged
        self._engage_t_s: float | None = None  # loop time of the first engagement (reference origin)
        self._engaged_at_s: float | None = None
        self._last_stepped_ms: int | None = None
        self._last_pwm: int | None = None
        self._pwm_carry = 0.0  # a controller that asks for it: the rounding left over, sent on the next tick
        self._missed_seen = 0  # the loop's missed deadlines told to the controller so far
        self._last_record: ControlRecord | None = None
        self._limit_deg = math.degrees(config.aileron_limit_rad)  # recorded each tick: plots draw the limit
        self._stale_ticks = 0
        self._heartbeat_lost = False
        self._t_rel_last = 0.0
        self._resume = False
        self.finished = False

    # -- helpers --------------------------------------------------------------------------------
    def _start_model_check(self, config: CompanionConfig, controller: RollController) -> None:
        """Build the in-flight model check (none for an excitation: no loop to predict; none for a
        planning controller, which judges itself against its own plan) and the envelope's tracking
        time from the designed loop's expected settling on its model. Lockstep: now (the flight is
        the same on every run); realtime: on a thread started once configured, so neither the
        start-up nor the configuration waits for the simulation (the check and the tracking time
        hold from the next engagement)."""
        if self.excitation is not None:
            return
        if getattr(controller, "reads_ahead", False) or hasattr(controller, "synchronous"):
            return
        if config.clock is ClockKind.LOCKSTEP:
            self._build_model_check(config, controller.lead_s)
        else:
            import threading

            self._check_thread = threading.Thread(target=self._build_model_check, args=(config, controller.lead_s),
                                                  daemon=True, name="model-check")

    def _build_model_check(self, config: CompanionConfig, lead_s: float) -> None:
        try:
            make = _shadow(config)  # the flight's controller, built again (fresh: never stepped)
            check = ModelCheck(make, config.model, config.period_s)
            key = (repr(config.controller_spec()), config.period_s, config.aileron_limit_rad)
            if key not in _SETTLING:  # the same design's settling is the same: once per process
                _SETTLING[key] = expected_settling_s(make, config.model, config.period_s)
            settle = _SETTLING[key]
        except (ValueError, ArithmeticError, np.linalg.LinAlgError, ProtocolError):
            return
        self.expected_settling_s = settle
        self._tracking_s = tracking_time_s(settle, lead_s)
        self._built_check = check  # last: the engagement takes both

    def model_check_summary(self) -> dict[str, Any] | None:
        """The model check's figures for the run summary (None for an excitation)."""
        mc = self.model_check
        if mc is None:
            return None
        return {"expected_settling_s": self.expected_settling_s, "tracking_s": self.envelope.tracking_s,
                "max_abs_error_deg": math.degrees(mc.max_abs_error_rad), "reports": mc.reports}

    def _event(self, kind: str, text: str, data: dict[str, Any] | None = None) -> None:
        self.events.append((kind, text, data or {}))

    def _fire(self, event: Event, reason: str = "", values: dict[str, Any] | None = None) -> bool:
        before = self.state.mode
        if not self.state.fire_if(event):
            return False
        after = self.state.mode
        self._event(MODE_EVENT, f"{before.value} -> {after.value} on {event.value}" + (f": {reason}" if reason else ""),
                    mode_change(before.value, event.value, after.value, reason, values))
        return True

    def _protect(self, breach: Breach) -> list[MAVLinkMessage]:
        """Release the channel at once for ``breach``; flying again needs a mode cycle."""
        engaged_s = self.loop_time_s(self.attitude.received_s if self.attitude is not None else 0.0) - self._engaged_loop_s
        breach = Breach(breach.check, breach.reason, {**breach.values, "engaged_s": engaged_s})
        self.breaches.append(breach)
        if self.attitude is not None:
            self._protected_stepped_ms = self.attitude.time_boot_ms  # this sample is answered by the release
        self.counters.protection_trips += 1
        self._event("protection", f"{breach.check.value}: {breach.reason}; aileron released, "
                    "re-engages only after the autopilot leaves MANUAL and comes back",
                    {"check": breach.check.value, "values": dict(breach.values)})
        self._fire(Event.BREACH, breach.reason, {"check": breach.check.value, **breach.values})
        return [self._release()]

    def _override(self, pwm: int) -> MAVLinkMessage:
        """The command putting ``pwm`` [us] on the roll channel (RC_CHANNELS_OVERRIDE or MANUAL_CONTROL)."""
        assert self.rc is not None and self.target_system is not None
        return command_message(self.config.output, self.target_system, self.target_component,
                               self.rc.roll_channel, self.rc.rc_map, pwm)

    def _release_msg(self) -> MAVLinkMessage:
        assert self.rc is not None and self.target_system is not None
        return release_message(self.config.output, self.target_system, self.target_component, self.rc.roll_channel)

    def _release(self) -> MAVLinkMessage:
        self.counters.releases += 1
        self._last_pwm = None
        self._pwm_carry = 0.0
        return self._release_msg()

    def hello(self) -> MAVLinkMessage:
        """What announces us before the autopilot is heard: a broadcast read of the GCS id parameter."""
        name = b"MAV_GCS_SYSID"
        return dialect.MAVLink_param_request_read_message(self.target_system or 0, 0, name, -1)

    def withhold(self, msgs: list[MAVLinkMessage]) -> list[MAVLinkMessage]:
        """Dry run: drop every override and release (counted); otherwise ``msgs`` unchanged."""
        if not self.config.dry_run:
            return msgs
        kept = [m for m in msgs if m.get_type() not in _OVERRIDE_NAMES]
        self.counters.dry_run_withheld += len(msgs) - len(kept)
        return kept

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
            if self.gcs_watch is not None and self.gcs_watch.on_heartbeat(msg, now_s):
                self._gcs_lost_said = False
                self._event("gcs", f"ground station seen (system {src}, component {msg.get_srcComponent()})",
                            {"sysid": src, "compid": msg.get_srcComponent()})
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
            if self.custom_mode is not None and int(msg.custom_mode) != self.custom_mode:
                self._event("autopilot", f"mode {self.custom_mode} -> {int(msg.custom_mode)}",
                            {"from": self.custom_mode, "to": int(msg.custom_mode)})
            self.custom_mode = int(msg.custom_mode)
            out: list[MAVLinkMessage] = []
            back = self._heartbeat_lost
            self._heartbeat_lost = False
            if back:
                self._event("link", "autopilot heartbeat is back")
            if self._fire(Event.HEARTBEAT) or (back and self._fire(Event.LINK_BACK)):
                extra = ({dialect.MAVLINK_MSG_ID_RC_CHANNELS: _RC_CHANNELS_INTERVAL_US}
                         if self.switch is not None else {})
                self.handshake = Handshake(
                    self.target_system, self.target_component, int(round(1e6 / self.config.rate_hz)),
                    sysid=self.config.sysid, period_s=self.config.period_s, extra_intervals_us=extra,
                )
                out += self.handshake.poll(now_s)
            if self.custom_mode != ids.PlaneMode.MANUAL:
                self._after_failsafe = False  # the pilot changed mode: the next engagement is explicit
                if self._fire(Event.MODE_LEFT, f"autopilot mode {self.custom_mode}, not MANUAL",
                              {"custom_mode": self.custom_mode}):
                    out.append(self._release())
            return out
        if self.target_system is None or src != self.target_system:
            self.counters.foreign_rx += 1
            return []
        if name == "ATTITUDE":
            roll = float(msg.roll)
            rate = float(msg.rollspeed)
            if not math.isfinite(roll) or abs(roll) > math.pi or not math.isfinite(rate):
                # a wild value, not a missing one: counted and said as such, then treated as missing
                self.counters.attitude_invalid += 1
                what = (f"roll {roll!r} rad" if not (math.isfinite(roll) and abs(roll) <= math.pi)
                        else f"rollspeed {rate!r} rad/s") + " (out of range or not finite)"
                self._last_wild = (now_s, what)
                if not self._wild_reported:
                    self._wild_reported = True
                    self._event("input", f"wild ATTITUDE from the autopilot: {what}; treated as missing",
                                {"roll_rad": roll if math.isfinite(roll) else str(roll),
                                 "rollspeed_rad_s": rate if math.isfinite(rate) else str(rate)})
                return []
            self._wild_reported = False
            if self.attitude is not None and msg.time_boot_ms == self.attitude.time_boot_ms:
                self.counters.attitude_repeats += 1
                if copy_is_news(self._answered_mono_ns, self._answered_rx_ns, mono_ns):
                    self._repeat_unanswered = True
                else:
                    self.counters.attitude_crossed += 1
            if self.attitude is not None and 0 < self.attitude.time_boot_ms - int(msg.time_boot_ms) <= _LATE_MS:
                # overtaken on the link (delay jitter): the newer sample already in hand stays; a
                # jump back by more is a restarted autopilot clock, taken as it comes
                self.counters.attitude_late += 1
                return []
            self.attitude = Attitude(int(msg.time_boot_ms), roll, float(msg.rollspeed), now_s, mono_ns)
            return []
        if name == "RC_CHANNELS" and self.switch is not None:
            self.switch.on_rc_channels(msg, now_s)
            if self.state.mode is Mode.ENGAGED:
                why = self.switch.why_not(now_s)
                if why is not None:  # released the moment it drops, not at the next housekeeping
                    return self._consent_lost(why, "engage-switch")
            return []
        if name == "VFR_HUD":
            speed = float(msg.airspeed)
            self.airspeed_m_s = speed if math.isfinite(speed) and speed >= MIN_AIRSPEED_M_S else None
            return []
        if name == "SERVO_OUTPUT_RAW":
            port = int(getattr(msg, "port", 0))
            for i in range(1, 17):
                v = getattr(msg, f"servo{i}_raw", None)
                if v:
                    self.servo_pwm[i + 8 * port] = int(v)
            if self.state.mode is Mode.ENGAGED and self.rc is not None and not self.config.dry_run:
                # (a dry run's commands never reach the servo: nothing to compare them with)
                ch = self.config.servo_channel or self.rc.roll_channel
                if ch in self.servo_pwm:
                    breach = self.envelope.servo(self.loop_time_s(now_s), self.rc.rc_map.norm_from_pwm(self.servo_pwm[ch]))
                    if breach is not None:
                        return self._protect(breach)
            return []
        if self.handshake is not None and self.state.mode in (Mode.CONFIGURING, Mode.REFUSED):
            out = self.handshake.on_message(msg, now_s)
            self._check_handshake(now_s)
            return out
        return []

    def _consent_lost(self, why: str, source: str) -> list[MAVLinkMessage]:
        self.counters.consent_releases += 1
        self._event("consent", f"{why}; aileron released", {"source": source, "reason": why})
        self._fire(Event.CONSENT_LOST, why, {"source": source})
        return [self._release()]

    def consent_why_not(self, now_s: float) -> tuple[str, str] | None:
        """None when the engage switch and the ground station watch allow engaging now; else
        (reason, source) with source ``engage-switch`` or ``ground-station``."""
        for w, source in ((self.switch, "engage-switch"), (self.gcs_watch, "ground-station")):
            if w is not None:
                why = w.why_not(now_s)
                if why is not None:
                    return why, source
        return None

    def _waiting_for_consent(self, now_s: float) -> bool:
        """All else is ready: True (and said once per reason) while the switch or ground station says no."""
        no = self.consent_why_not(now_s)
        if no is None:
            self._consent_said = None
            return False
        if no[0].split(" at ")[0] != (self._consent_said or "").split(" at ")[0]:
            self._event("consent", f"waiting: {no[0]}", {"source": no[1], "reason": no[0], "waiting": True})
        self._consent_said = no[0]
        return True

    def link_lost(self, why: str) -> list[MAVLinkMessage]:
        """The serial device went away: release, and fly again only once configured afresh."""
        self.counters.link_losses += 1
        owned = self.state.mode in OWNS_CHANNEL
        self._event("failsafe" if owned else "link", why + ("; aileron released" if owned else ""),
                    {"link": "lost"})
        out: list[MAVLinkMessage] = []
        if self.last_heartbeat_s is not None and not self._heartbeat_lost:
            self._heartbeat_lost = True  # the next heartbeat is a link coming back: configure afresh
            self.counters.stale_events += 1
            if owned:
                self._after_failsafe = True
                out.append(self._release())  # for the record; the port has nowhere to send it
            self._fire(Event.HEARTBEAT_LOST, why)
        return out

    def _check_handshake(self, now_s: float = 0.0) -> None:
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
            refusals = hs.refusals()
            if refusals:
                texts = tuple(r.text() for r in refusals)
                if self.state.mode is Mode.CONFIGURING or texts != self._refused_texts:
                    self.counters.refusals += 1
                    for r in refusals:
                        self._event("refused", r.text(), r.as_dict())
                if self.state.mode is Mode.CONFIGURING:
                    self._next_recheck_s = now_s + _RECHECK_S
                self.refused = refusals
                self._refused_texts = texts
                self._fire(Event.REFUSED, "; ".join(texts), {"refusals": [r.as_dict() for r in refusals]})
                return
            if self.state.mode is Mode.REFUSED:
                self._event("config", "the autopilot's override rules are fixed: "
                            + "; ".join(self._refused_texts) + " no longer hold", {})
                self.refused = []
                self._refused_texts = ()
            gcs = hs.gcs_ids()
            for w in hs.check_warnings():
                self._event("warning", w)
            self._event(
                "config",
                f"aileron on RC{self.rc.roll_channel} "
                f"{self.rc.rc_map.min_pwm}/{self.rc.rc_map.trim_pwm}/{self.rc.rc_map.max_pwm}"
                f"{' reversed' if self.rc.rc_map.reversed else ''}; ground station ids "
                f"{gcs.describe() if gcs else '?'}, our id {self.config.sysid}; output {self.config.output.value}",
                {"roll_channel": self.rc.roll_channel, "min_pwm": self.rc.rc_map.min_pwm,
                 "trim_pwm": self.rc.rc_map.trim_pwm, "max_pwm": self.rc.rc_map.max_pwm,
                 "reversed": self.rc.rc_map.reversed, "output": self.config.output.value,
                 "gcs_param": gcs.param if gcs else None, "gcs_lo": gcs.lo if gcs else None,
                 "gcs_hi": gcs.hi if gcs else None, "sysid": self.config.sysid,
                 "params": {k: v for k, v in hs.params.items()}},
            )
            self._fire(Event.CONFIGURED)
            if self._check_thread is not None and self._check_thread.ident is None:
                self._check_thread.start()  # realtime: the model check is built once configured

    # -- time -----------------------------------------------------------------------------------
    def housekeeping(self, now_s: float) -> list[MAVLinkMessage]:
        """Heartbeat, handshake retries, staleness and engagement; call often."""
        out: list[MAVLinkMessage] = []
        mode = self.state.mode
        if mode is Mode.STOPPED:
            return out
        if self.last_heartbeat_s is None and now_s >= self._next_hello_s:
            self._next_hello_s = now_s + _HELLO_PERIOD_S
            out.append(self.hello())
        hb_stale = self.last_heartbeat_s is None or now_s - self.last_heartbeat_s > self.config.heartbeat_timeout_s
        if mode is Mode.CONFIGURING and self.handshake is not None:
            out += self.handshake.poll(now_s)
            self._check_handshake(now_s)
        if mode is Mode.REFUSED and self.handshake is not None and now_s >= self._next_recheck_s:
            self._next_recheck_s = now_s + _RECHECK_S
            out += [self.handshake._param_msg(r.param) for r in self.refused]
            if any(r.param == "MAV_GCS_SYSID" for r in self.refused):
                out.append(self.handshake._param_msg("MAV_GCS_SYSID_HI"))
        if self.gcs_watch is not None and self.gcs_watch.lost(now_s) and not self._gcs_lost_said:
            self._gcs_lost_said = True
            why = self.gcs_watch.why_not(now_s) or "ground station lost"
            if self.state.mode is Mode.ENGAGED:
                return out + self._consent_lost(why, "ground-station")
            self._event("gcs", why, {"lost": True})
        if hb_stale and self.last_heartbeat_s is not None and not self._heartbeat_lost:
            self._heartbeat_lost = True
            self.counters.stale_events += 1
            owned = self.state.mode in OWNS_CHANNEL
            self._event("failsafe" if owned else "link",
                        f"autopilot heartbeat older than {self.config.heartbeat_timeout_s:g} s"
                        + ("; aileron released" if owned else ""))
            self._fire(Event.HEARTBEAT_LOST)
            if owned:
                self._after_failsafe = True
                out.append(self._release())
            return out
        if self.state.mode is Mode.ENGAGED:
            no = self.consent_why_not(now_s)
            if no is not None:  # e.g. RC_CHANNELS stopped coming: the switch is not known to be high
                return out + self._consent_lost(*no)
        if self.state.mode is Mode.ENGAGED and not self._attitude_fresh(now_s):
            self.counters.stale_events += 1
            timeout = self.config.effective_stale_timeout_s
            last_wild = self._last_wild
            wild = last_wild is not None and now_s - last_wild[0] <= timeout
            if wild and last_wild is not None:
                why = (f"no valid ATTITUDE for {timeout:g} s: the autopilot sends wild values "
                       f"({last_wild[1]}; {self.counters.attitude_invalid} so far)")
            else:
                why = f"no ATTITUDE for {timeout:g} s"
            self._event("failsafe", why + "; aileron released",
                        {"wild": wild, "attitude_invalid": self.counters.attitude_invalid})
            self._fire(Event.ATTITUDE_STALE, why)
            self._after_failsafe = True
            out.append(self._release())
            return out
        if (
            self.state.mode in (Mode.STANDBY, Mode.FAILSAFE)
            and not hb_stale
            and self.custom_mode == ids.PlaneMode.MANUAL
            and self._attitude_fresh(now_s)
            and self.rc is not None
            and not self._heartbeat_lost  # a lost link flies again only once configured afresh
            and not self._waiting_for_consent(now_s)
        ):
            if self._after_failsafe and self._auto_reengagements >= self.config.max_reengagements:
                self.counters.protection_trips += 1
                why = (f"link failsafe {self._auto_reengagements + 1} since the last explicit engagement: "
                       f"more than --max-reengagements {self.config.max_reengagements}")
                self._event("protection", why + "; re-engages only after the autopilot leaves MANUAL and comes back",
                            {"check": "reengagements", "values": {"limit": self.config.max_reengagements}})
                self._fire(Event.REENGAGE_LIMIT, why, {"limit": self.config.max_reengagements})
                return out
            self._engage(now_s)
        return out

    def _engage(self, now_s: float) -> None:
        automatic = self._after_failsafe
        self._after_failsafe = False
        parts = ["MANUAL", "fresh ATTITUDE"]
        if self.switch is not None:
            parts.append(f"RC{self.switch.channel} at {self.switch.pwm} us")
        if self.gcs_watch is not None and self.gcs_watch.last_s is not None:
            parts.append("ground station heard")
        if automatic:
            parts.append("automatic re-engagement after a link failsafe")
        self._fire(Event.ENGAGE_OK, ", ".join(parts),
                   {"automatic": automatic, "engage_pwm": self.switch.pwm if self.switch else None,
                    "dry_run": self.config.dry_run})
        self.counters.engagements += 1
        if automatic:
            self._auto_reengagements += 1
            self.counters.reengagements += 1
        else:
            self._auto_reengagements = 0
        u0 = 0.0
        u0_norm = None
        ch = self.config.servo_channel or (self.rc.roll_channel if self.rc is not None else 1)
        if self.rc is not None and ch in self.servo_pwm:
            u0_norm = self.rc.rc_map.norm_from_pwm(self.servo_pwm[ch])
            u0 = u0_norm * self.config.aileron_limit_rad
        if not automatic:
            self.controller.reset(u0)
        if self._built_check is not None and self.model_check is None:
            self.model_check = self._built_check
            self.envelope.tracking_s = self._tracking_s
        if self.model_check is not None and self.attitude is not None:
            self.model_check.reset(self.attitude.roll_rad, u0)
        # else the controller resumes as it stopped, as the reference does (it was not stepped during
        # the failsafe): a reset to the aileron's last position held the middle of a transient in
        # the integrator and ran the roll past the reference, and one to r / G(0) overshoots as
        # much (tests/test_reengagement.py flies each); neither is a steady state of the loop.
        self.envelope.reset(self.loop_time_s(now_s), u0_norm)
        self._resume = self.counters.engagements > 1
        self._last_stepped_ms = None
        self._stale_ticks = 0
        self._engaged_at_s = now_s
        self._engaged_loop_s = self.loop_time_s(now_s)
        self._dry_breaches = set()

    def stop(self) -> list[MAVLinkMessage]:
        """Exit: release the channel if we hold it."""
        owned = self.state.mode in OWNS_CHANNEL
        self._fire(Event.STOP)
        return [self._release()] if owned and self.rc is not None else []

    def since_first_engagement_s(self, now_s: float) -> float | None:
        """Time since the first engagement [s], failsafes and releases included (None before it).

        In realtime, scheduler time. In lockstep the vehicle's clock while fresh ATTITUDE comes in
        (it runs faster or slower than the wall, as the plant can), the wall clock while none does
        (a plant that stopped for good stops the vehicle's clock too). Uninterrupted, this equals the
        flown time, so a complete flight always ends by its duration first.
        """
        if self.first_engaged_s is None:
            return None
        if self.config.clock is not ClockKind.LOCKSTEP:
            return now_s - self.first_engaged_s
        if self._bound_mark is None:
            self._bound_mark = (self.first_engaged_s, self._first_engaged_loop_s)
        wall0, vehicle0 = self._bound_mark
        vehicle = self.loop_time_s(now_s)
        if self._attitude_fresh(now_s) and vehicle >= vehicle0:
            self._bound_s += vehicle - vehicle0
        else:  # stale, or a restarted vehicle clock: the wall clock goes on
            self._bound_s += max(0.0, now_s - wall0)
        self._bound_mark = (now_s, vehicle)
        return self._bound_s

    # -- control --------------------------------------------------------------------------------
    def loop_time_s(self, now_s: float) -> float:
        """The controller's time: vehicle time in lockstep, scheduler time in realtime."""
        if self.config.clock is ClockKind.LOCKSTEP and self.attitude is not None:
            return self.attitude.time_boot_ms / 1000.0
        return now_s

    def _reference(self, t_rel_s: float) -> float:
        """The reference at a time since engage: the plan's, or the shape's [rad]."""
        return self._reference_at(t_rel_s)

    def _standby_flies_on(self, now_s: float) -> bool:
        """Lockstep, not engaged: whether simulated time must move on without us. Not before the
        first engagement when nothing but the configuration stands in its way (the companion
        engages on the next sample, so every run engages at the same simulated instant); yes once
        it has been engaged, or while the switch, the ground station or the mode says no."""
        return (self.counters.engagements > 0 or self.consent_why_not(now_s) is not None
                or (self.custom_mode is not None and self.custom_mode != ids.PlaneMode.MANUAL))

    def tick(self, now_s: float, *, period_error_ns: int | None = None, missed: int = 0) -> TickResult:
        """One control step if engaged: newest ATTITUDE -> controller -> envelope -> override."""
        res = TickResult()
        self._tick_now_s = now_s
        skipped = max(0, int(missed) - self._missed_seen)  # periods the loop skipped since the last tick
        self._missed_seen = max(self._missed_seen, int(missed))
        if self._answers_unengaged(now_s):
            res.send.append(self._release_msg())
            return res
        if self.state.mode is not Mode.ENGAGED or self.attitude is None or self.rc is None:
            return res
        t_rel = self._time_since_engage_s(now_s)
        if self._flight_over(t_rel):
            res.send += self.stop()
            self.finished = True
            return res
        stepping = self._stepping()
        if stepping is None and not self._repeat_unanswered:
            return res  # lockstep: a copy of the sample answered (it crossed the answer), or an older one
        self._repeat_unanswered = False
        self.counters.ticks += 1
        if stepping is None:
            rec = self._held_record(t_rel)
        else:
            if skipped and getattr(self.controller, "counts_missed", False):
                # the periods the loop skipped after an overrun held the last command: a controller
                # that runs a model in time (plan) advances it by them before this step
                self.controller.skip(skipped)  # type: ignore[attr-defined]
            r, step = self._control_step(t_rel, held=stepping)
            rec = self._control_record(t_rel, r, step)
            breach = self._judge(self.loop_time_s(now_s), step, rec)
            if breach is not None:
                res.send += self._protect(breach)
                res.record = self._released_record(rec, breach, period_error_ns, missed)
                return res
        rec["period_error_ns"] = period_error_ns
        rec["missed_deadlines"] = missed
        self._last_record = rec
        assert self._last_pwm is not None  # a stepped tick set it; a held one repeats it
        res.send.append(self._override(self._last_pwm))
        res.record = rec
        return res

    def answered(self, mono_ns: int) -> None:
        """The loop sent this tick's answer at ``mono_ns`` (monotonic clock, as ``on_message``'s)."""
        self._answered_mono_ns = mono_ns
        self._answered_rx_ns = self.attitude.received_mono_ns if self.attitude is not None else 0

    def _answers_unengaged(self, now_s: float) -> bool:
        """Lockstep, protected or standing by: whether this tick answers the new ATTITUDE with a release.

        The plant advances only on an override; answering each new ATTITUDE with a release lets
        the aircraft fly on without us, as it would in real time: after a protection trip, and
        while not engaged (the engage switch low, the ground station silent, the autopilot out of
        MANUAL), so that the switch or the mode can change at all. A repeat of the sample already
        answered means the answer was lost on the link: it is answered again, or the plant would
        wait for it for ever (it steps at most once per ATTITUDE).
        """
        a = self.attitude
        due = (self.state.mode in (Mode.PROTECTED, Mode.STANDBY) and self.config.clock is ClockKind.LOCKSTEP
               and self.rc is not None and a is not None
               and (a.time_boot_ms not in (self._protected_stepped_ms, self._last_stepped_ms)
                    or self._repeat_unanswered)
               and (self.state.mode is Mode.PROTECTED or self._standby_flies_on(now_s)))
        if due and a is not None:
            self._protected_stepped_ms = a.time_boot_ms
            self._repeat_unanswered = False
        return due

    def _time_since_engage_s(self, now_s: float) -> float:
        """The reference's time [s]: loop time since the first engagement, less the time not engaged."""
        t = self.loop_time_s(now_s)
        if self._engage_t_s is None:
            self._engage_t_s = t
            # the run's bound counts from the same instant as the flown time, on the same clocks
            self.first_engaged_s = now_s
            self._first_engaged_loop_s = t
        elif self._resume:
            # re-engaged after a failsafe: the reference goes on from where it stopped (the vehicle
            # clock may have jumped, e.g. a restarted autopilot's time_boot_ms starts again at 0)
            self._engage_t_s = t - self._t_rel_last
        self._resume = False
        self._t_rel_last = t - self._engage_t_s
        return self._t_rel_last

    def _flight_over(self, t_rel: float) -> bool:
        """Whether the flight ends on this tick: its duration flown, or an excitation past the bank limit."""
        if self.config.duration_s > 0 and t_rel >= self.config.duration_s:
            return True
        a = self.attitude
        if self.excitation is not None and a is not None and abs(a.roll_rad) > self.config.bank_limit_rad:
            # open loop nothing brings the wings back: past the bank limit the excitation ends
            self._event("safety", f"roll {math.degrees(a.roll_rad):.1f} deg beyond the bank limit "
                        f"{math.degrees(self.config.bank_limit_rad):g} deg during the excitation; aileron released")
            return True
        return False

    def _stepping(self) -> bool | None:
        """Whether the controller steps on this tick: None (the last command is repeated), False (on a
        new sample), True (on the sample held).

        Realtime: a tick without a new sample steps the controller on the newest one held (a
        sampler's zero-order hold), so its discrete time keeps pace with the aircraft's; a link
        that loses or delays samples otherwise stretches the feed-forward and the prediction in
        time. Lockstep: no new sample means simulated time has not moved: nothing to step.
        """
        assert self.attitude is not None
        new_sample = self.attitude.time_boot_ms != self._last_stepped_ms
        hold_sample = not new_sample and self._last_pwm is not None and self.config.clock is ClockKind.REALTIME
        if not (new_sample or self._last_pwm is None or hold_sample):
            return None
        return hold_sample

    def _control_step(self, t_rel: float, *, held: bool) -> tuple[float | None, ControlStep]:
        """Step the controller on the newest sample: (the reference, None for an open-loop
        excitation; the step). Sets the command to send."""
        a, rc = self.attitude, self.rc
        assert a is not None and rc is not None
        if held:
            self._stale_ticks += 1
            self.counters.held_ticks += 1
        else:
            self._stale_ticks = 0
        r = self._reference(t_rel)
        lead = self.controller.lead_s  # a previewing controller also reads the reference ahead
        if lead > 0.0 and getattr(self.controller, "reads_ahead", False):
            # a planning controller reads the reference anywhere within its preview
            step = self.controller.step(r, a.roll_rad, self._reference(t_rel + lead),  # type: ignore[call-arg]
                                        ahead=lambda s: self._reference(t_rel + s))
        elif lead > 0.0:
            step = self.controller.step(r, a.roll_rad, self._reference(t_rel + lead))
        else:
            step = self.controller.step(r, a.roll_rad)
        ref_v = self.config.reference_airspeed_m_s
        if ref_v is not None and self.excitation is None:
            if self.airspeed_m_s is None and not self._airspeed_missing_said:
                self._airspeed_missing_said = True
                self._event("warning", f"the model holds at {ref_v:g} m/s but the autopilot reports no airspeed "
                            "(VFR_HUD): the loop flies unscaled", {"reference_airspeed_m_s": ref_v})
            self._scale = airspeed_scale(ref_v, self.airspeed_m_s)
            step = scaled_step(step, self._scale, self.config.aileron_limit_rad)
        self.counters.controller_steps += 1
        self._last_stepped_ms = a.time_boot_ms
        u_norm = step.u_rad / self.config.aileron_limit_rad
        if getattr(self.controller, "spreads_rounding", False):
            # one microsecond of PWM moves a non-integrating roll's steady state by more than a small
            # step's settling band, so a loop with integral action cycles between two PWM values; the
            # rounding left over is sent on the next tick instead (first-order error feedback): the
            # mean PWM is the command, and the tick-to-tick alternation is far above the roll's band
            self._last_pwm, self._pwm_carry = rc.rc_map.pwm_carrying(u_norm, self._pwm_carry)
        else:
            self._last_pwm = rc.rc_map.pwm_from_norm(u_norm)
        self._predicted = None
        if self.model_check is not None:
            off = self.model_check.step(t_rel, r, a.roll_rad, self._reference(t_rel + lead) if lead > 0.0 else None)
            self._predicted = self.model_check.predicted_rad
            if off is not None:
                self._event("model", f"the aircraft does not follow the model: roll {off['roll_deg']:.1f} deg, "
                            f"the designed loop on the model predicts {off['predicted_deg']:.1f} deg (error "
                            f"{off['error_deg']:+.1f} deg beyond {off['limit_deg']:.1f} deg for {off['seconds']:.1f} s)",
                            off)
        return (None if self.excitation is not None else r), step

    def _control_record(self, t_rel: float, r: float | None, step: ControlStep) -> ControlRecord:
        """What a stepped tick records."""
        a = self.attitude
        assert a is not None and self._last_pwm is not None
        rec: ControlRecord = {
            "tick": self.counters.ticks,
            "t_s": t_rel,
            "mode": self.state.mode.value,
            "reference_rad": r,
            "roll_rad": a.roll_rad,
            # none (NaN, a controller without an augmented output) recorded as null: the same bytes,
            # and a record the writer encodes without a walk over its values
            "augmented_rad": step.augmented_rad if math.isfinite(step.augmented_rad) else None,
            "error_rad": step.error_rad,
            "terms": dict(step.terms),
            "aileron_rad": step.u_rad,
            "aileron_deg": math.degrees(step.u_rad),
            "aileron_unsat_rad": step.u_unsat_rad,
            "aileron_limit_deg": self._limit_deg,
            "aileron_pwm": self._last_pwm,
            "saturated": step.u_rad != step.u_unsat_rad,
            "attitude_time_boot_ms": a.time_boot_ms,
            "stepped": True,
            "stale_ticks": self._stale_ticks,
            "roll_rate_rad_s": a.rollspeed_rad_s,
            "dry_run": self.config.dry_run,
            "predicted_roll_rad": self._predicted,
        }
        if self.config.reference_airspeed_m_s is not None and self.excitation is None:
            rec["airspeed_scale"] = self._scale
            rec["airspeed_m_s"] = self.airspeed_m_s
        if self._stale_ticks >= self.config.stale_ticks and self._stale_ticks > 0:
            rec["stale"] = True
        return rec

    def _held_record(self, t_rel: float) -> ControlRecord:
        """No new sample (lockstep): the last command is held and the controller not stepped."""
        self._stale_ticks += 1
        self.counters.held_ticks += 1
        base = self._last_record
        assert base is not None  # a held tick follows a stepped one
        rec: ControlRecord = {**base, "tick": self.counters.ticks, "t_s": t_rel, "stepped": False,
                              "stale_ticks": self._stale_ticks}
        if self.config.clock is ClockKind.REALTIME and self._stale_ticks >= self.config.stale_ticks:
            rec["stale"] = True
        return rec

    def _judge(self, t_s: float, step: ControlStep, rec: ControlRecord) -> Breach | None:
        """The envelope's verdict on a stepped tick at loop time ``t_s`` (recorded in ``rec``); a dry
        run records what would have tripped and flies on (None)."""
        a, rc = self.attitude, self.rc
        assert a is not None and rc is not None
        breach = self.envelope.step(
            # an excitation has no reference: its error is neutral, the bank, rate, saturation
            # and servo checks still hold
            t_s, roll_rad=a.roll_rad, rollspeed_rad_s=a.rollspeed_rad_s,
            error_rad=step.error_rad if self.excitation is None else 0.0,
            u_rad=step.u_rad, saturated=rec["saturated"], u_norm=rc.rc_map.norm_from_pwm(rec["aileron_pwm"]),
            predicted_rad=step.predicted_rad if self.excitation is None else math.nan,
        )
        rec["envelope"] = self.envelope.usage
        if breach is not None and self.config.dry_run:
            # a shadow flight: the pilot flies, so the tracking checks judge the pilot's roll,
            # not ours; what the envelope would have done is recorded (once per check and
            # engagement), and the shadow goes on
            rec["protection_would_trip"] = breach.check.value
            if breach.check.value not in self._dry_breaches:
                self._dry_breaches.add(breach.check.value)
                self._event("protection", f"dry run: would have released: {breach.check.value}: {breach.reason}",
                            {"check": breach.check.value, "values": dict(breach.values), "dry_run": True})
            return None
        return breach

    def _released_record(self, rec: ControlRecord, breach: Breach, period_error_ns: int | None,
                         missed: int) -> ControlRecord:
        """The record of a tick on which the envelope released the aileron."""
        assert self.rc is not None
        rec["mode"] = Mode.PROTECTED.value
        rec["protection"] = breach.check.value
        rec["aileron_pwm"] = ids.RC_RELEASE if self.rc.roll_channel <= ids.RC_CHANNELS_LOW else ids.RC_RELEASE_HIGH
        rec["period_error_ns"] = period_error_ns
        rec["missed_deadlines"] = missed
        self._last_record = None
        return rec


_SETTLING: dict[tuple[str, float, float], float] = {}


def _shadow(config: CompanionConfig) -> Callable[[], RollController]:
    spec = config.controller_spec()
    return lambda: build_controller(spec, config.period_s, u_limit_rad=config.aileron_limit_rad)


def _plant_dc(model: Any) -> tuple[int, float]:
    """Sign of the design model's DC gain (roll per aileron: +1 thesis-roll, -1 f16-lateral) and 1 / G(0).

    From the model's polynomials (the ratio of their constant terms), so the flight process does not
    import python-control; a model with a pole at the origin takes the sign of its lowest non-zero
    coefficients and 1 / G(0) = 0.
    """
    m = roll_model(model)
    num = [c for c in reversed(m.num) if c != 0.0]
    den = [c for c in reversed(m.den) if c != 0.0]
    if not num or not den:
        return 1, 0.0
    sign = 1 if num[0] * den[0] >= 0 else -1
    n0, d0 = m.num[-1], m.den[-1]
    return sign, (d0 / n0 if n0 != 0.0 else 0.0)
