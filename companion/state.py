"""Engagement modes of the companion as one transition table (a missing entry raises, state unchanged)."""

from __future__ import annotations

from enum import Enum

from companion.errors import CompanionError

__all__ = ["Mode", "Event", "TRANSITIONS", "OWNS_CHANNEL", "EngagementState", "IllegalTransition"]


class Mode(str, Enum):
    CONNECTING = "CONNECTING"  # no autopilot heartbeat yet (or it went stale before engaging)
    CONFIGURING = "CONFIGURING"  # heartbeat seen: requesting ATTITUDE rate, reading RC parameters
    STANDBY = "STANDBY"  # configured; waiting for MANUAL mode and fresh ATTITUDE
    ENGAGED = "ENGAGED"  # flying: one override per tick
    FAILSAFE = "FAILSAFE"  # was engaged, link went stale: channel released, listening
    PROTECTED = "PROTECTED"  # released by the envelope (or too many re-engagements): waits for a mode cycle
    REFUSED = "REFUSED"  # configured, but the autopilot would ignore or drop our overrides: never engages
    STOPPED = "STOPPED"  # exit: channel released, no more overrides


class Event(str, Enum):
    HEARTBEAT = "HEARTBEAT"  # the first valid autopilot heartbeat arrived
    CONFIGURED = "CONFIGURED"  # interval acknowledged (or given up on) and RC mapping read
    CONFIG_FAILED = "CONFIG_FAILED"  # parameters unanswered or unusable: start over
    ENGAGE_OK = "ENGAGE_OK"  # mode is MANUAL and ATTITUDE is fresh
    MODE_LEFT = "MODE_LEFT"  # the autopilot left MANUAL
    ATTITUDE_STALE = "ATTITUDE_STALE"  # no new ATTITUDE for --stale-timeout
    HEARTBEAT_LOST = "HEARTBEAT_LOST"  # no autopilot heartbeat for --heartbeat-timeout
    LINK_BACK = "LINK_BACK"  # heartbeats again after a loss (maybe a restarted autopilot)
    BREACH = "BREACH"  # the envelope protection tripped (bank, roll rate, tracking, servo)
    REENGAGE_LIMIT = "REENGAGE_LIMIT"  # link back once more than --max-reengagements allows
    REFUSED = "REFUSED"  # configured, and the override rules (GCS id, RC_OPTIONS, RC_OVERRIDE_TIME) say no
    CONSENT_LOST = "CONSENT_LOST"  # the engage switch dropped, or the ground station went silent
    STOP = "STOP"  # exit, Ctrl-C, SIGTERM, end of run


_ANY = tuple(m for m in Mode if m is not Mode.STOPPED)

TRANSITIONS: dict[tuple[Mode, Event], Mode] = {
    (Mode.CONNECTING, Event.HEARTBEAT): Mode.CONFIGURING,
    (Mode.CONFIGURING, Event.CONFIGURED): Mode.STANDBY,
    (Mode.CONFIGURING, Event.CONFIG_FAILED): Mode.CONNECTING,
    (Mode.CONFIGURING, Event.HEARTBEAT_LOST): Mode.CONNECTING,
    (Mode.STANDBY, Event.ENGAGE_OK): Mode.ENGAGED,
    (Mode.STANDBY, Event.HEARTBEAT_LOST): Mode.CONNECTING,
    (Mode.ENGAGED, Event.MODE_LEFT): Mode.STANDBY,
    (Mode.ENGAGED, Event.ATTITUDE_STALE): Mode.FAILSAFE,
    (Mode.ENGAGED, Event.HEARTBEAT_LOST): Mode.FAILSAFE,
    # failsafe: channel released, listening; fresh ATTITUDE in MANUAL flies again, and an autopilot
    # whose heartbeat comes back after a loss is configured afresh (a restarted one forgets intervals)
    (Mode.FAILSAFE, Event.ENGAGE_OK): Mode.ENGAGED,
    (Mode.FAILSAFE, Event.MODE_LEFT): Mode.STANDBY,
    (Mode.FAILSAFE, Event.LINK_BACK): Mode.CONFIGURING,
    # protection: released at once; only an explicit new engagement (the autopilot leaves MANUAL, then
    # comes back to it: STANDBY -> ENGAGED) flies again, never a link coming back
    (Mode.ENGAGED, Event.BREACH): Mode.PROTECTED,
    (Mode.FAILSAFE, Event.REENGAGE_LIMIT): Mode.PROTECTED,
    (Mode.STANDBY, Event.REENGAGE_LIMIT): Mode.PROTECTED,  # link back, reconfigured, one failsafe too many
    (Mode.PROTECTED, Event.MODE_LEFT): Mode.STANDBY,
    # refused: the rules are re-read while refused; fixed on the autopilot, it is configured
    (Mode.CONFIGURING, Event.REFUSED): Mode.REFUSED,
    (Mode.REFUSED, Event.CONFIGURED): Mode.STANDBY,
    (Mode.REFUSED, Event.HEARTBEAT_LOST): Mode.CONNECTING,
    # pilot consent withdrawn (switch low, ground station silent): released; engaging again is an
    # explicit engagement (STANDBY -> ENGAGED when consent is back)
    (Mode.ENGAGED, Event.CONSENT_LOST): Mode.STANDBY,
    **{(m, Event.STOP): Mode.STOPPED for m in _ANY},
}

# Modes in which the companion owns the aileron channel (leaving them means: release it).
OWNS_CHANNEL = frozenset({Mode.ENGAGED})


class IllegalTransition(CompanionError, ValueError):
    """An event that the current mode has no transition for."""


class EngagementState:
    """The current mode and the history of transitions (for the recording)."""

    def __init__(self) -> None:
        self.mode = Mode.CONNECTING
        self.history: list[tuple[Mode, Event, Mode]] = []

    def can(self, event: Event) -> bool:
        return (self.mode, event) in TRANSITIONS

    def fire(self, event: Event) -> Mode:
        """Apply ``event``; return the new mode. Raise IllegalTransition (mode unchanged) if none."""
        key = (self.mode, event)
        if key not in TRANSITIONS:
            raise IllegalTransition(f"no transition from {self.mode.value} on {event.value}")
        old = self.mode
        self.mode = TRANSITIONS[key]
        self.history.append((old, event, self.mode))
        return self.mode

    def fire_if(self, event: Event) -> bool:
        """Apply ``event`` when the current mode has a transition for it; True if it did."""
        if not self.can(event):
            return False
        self.fire(event)
        return True
