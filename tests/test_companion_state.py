"""The engagement table: one test per transition, and a missing entry raises leaving the mode as it was."""

import pytest

from companion.state import TRANSITIONS, EngagementState, Event, IllegalTransition, Mode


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
