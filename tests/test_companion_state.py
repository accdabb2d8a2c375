"""The engagement table: one test per transition, and a missing entry raises leaving the mode as it was."""

import pytest

from companion.state import (
    OWNS_CHANNEL,
    TRANSITIONS,
    EngagementState,
    Event,
    IllegalTransition,
    Mode,
)


def _at(mode: Mode) -> EngagementState:
    s = EngagementState()
    s.mode = mode
    return s


@pytest.mark.parametrize(("start", "event", "end"), sorted(
    ((a, e, b) for (a, e), b in TRANSITIONS.items()), key=lambda t: (t[0].value, t[1].value)))
def test_each_transition(start, event, end):
    s = _at(start)
    assert s.fire(event) is end
    assert s.mode is end
    assert s.history == [(start, event, end)]


def test_every_mode_but_stopped_can_stop():
    for m in Mode:
        if m is not Mode.STOPPED:
            assert TRANSITIONS[(m, Event.STOP)] is Mode.STOPPED


@pytest.mark.parametrize(("start", "event"), [
    (m, e) for m in Mode for e in Event if (m, e) not in TRANSITIONS])
def test_missing_entry_raises_and_keeps_mode(start, event):
    s = _at(start)
    with pytest.raises(IllegalTransition):
        s.fire(event)
    assert s.mode is start
    assert s.history == []
    assert s.fire_if(event) is False


def test_channel_released_paths_exist():
    # leaving ENGAGED is possible on every reason the issue names: mode change, stale link, exit
    assert TRANSITIONS[(Mode.ENGAGED, Event.MODE_LEFT)] is Mode.STANDBY
    assert TRANSITIONS[(Mode.ENGAGED, Event.ATTITUDE_STALE)] is Mode.FAILSAFE
    assert TRANSITIONS[(Mode.ENGAGED, Event.HEARTBEAT_LOST)] is Mode.FAILSAFE
    assert TRANSITIONS[(Mode.ENGAGED, Event.STOP)] is Mode.STOPPED
    # failsafe re-engages only through ENGAGE_OK (fresh data in MANUAL)
    assert TRANSITIONS[(Mode.FAILSAFE, Event.ENGAGE_OK)] is Mode.ENGAGED
    assert TRANSITIONS[(Mode.FAILSAFE, Event.LINK_BACK)] is Mode.CONFIGURING


def test_protection_needs_an_explicit_new_engagement():
    # a breach releases; from PROTECTED nothing flies again but the autopilot leaving MANUAL
    # (MODE_LEFT -> STANDBY, then ENGAGE_OK in MANUAL): neither fresh data nor a link coming back
    assert TRANSITIONS[(Mode.ENGAGED, Event.BREACH)] is Mode.PROTECTED
    assert TRANSITIONS[(Mode.PROTECTED, Event.MODE_LEFT)] is Mode.STANDBY
    for e in (Event.ENGAGE_OK, Event.LINK_BACK, Event.HEARTBEAT, Event.CONFIGURED):
        assert (Mode.PROTECTED, e) not in TRANSITIONS
    assert Mode.PROTECTED not in OWNS_CHANNEL
    # one link failsafe too many (--max-reengagements), before or after reconfiguring
    assert TRANSITIONS[(Mode.FAILSAFE, Event.REENGAGE_LIMIT)] is Mode.PROTECTED
    assert TRANSITIONS[(Mode.STANDBY, Event.REENGAGE_LIMIT)] is Mode.PROTECTED
    s = EngagementState()
    for e in (Event.HEARTBEAT, Event.CONFIGURED, Event.ENGAGE_OK, Event.BREACH, Event.MODE_LEFT, Event.ENGAGE_OK):
        s.fire(e)
    assert s.mode is Mode.ENGAGED
    assert [h[2] for h in s.history] == [Mode.CONFIGURING, Mode.STANDBY, Mode.ENGAGED, Mode.PROTECTED,
                                         Mode.STANDBY, Mode.ENGAGED]


def test_refused_never_engages_and_consent_releases():
    # the autopilot would ignore our overrides: no path from REFUSED to ENGAGED but through
    # CONFIGURED (the rules re-read and fixed), and a lost link starts over
    assert TRANSITIONS[(Mode.CONFIGURING, Event.REFUSED)] is Mode.REFUSED
    assert (Mode.REFUSED, Event.ENGAGE_OK) not in TRANSITIONS
    assert TRANSITIONS[(Mode.REFUSED, Event.CONFIGURED)] is Mode.STANDBY
    assert TRANSITIONS[(Mode.REFUSED, Event.HEARTBEAT_LOST)] is Mode.CONNECTING
    assert Mode.REFUSED not in OWNS_CHANNEL
    # the switch or the ground station gone: released, and the next engagement is explicit
    assert TRANSITIONS[(Mode.ENGAGED, Event.CONSENT_LOST)] is Mode.STANDBY
