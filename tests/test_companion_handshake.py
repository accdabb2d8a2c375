"""Handshake: 511 request, RCMAP_ROLL then RC<n>_*, retries on the time argument, failure after max tries."""

from companion.handshake import Handshake
from protocol.codec import Codec
from protocol.mavlink import dialect as d


def _from_ap(msg):
    """Give ``msg`` the autopilot's header by sending it through a real codec."""
    a, b = Codec(1, 1), Codec(255, 191)
    return b.feed(a.encode(msg))[0].msg


def _pv(name, value):
    return _from_ap(d.MAVLink_param_value_message(name.encode(), value, d.MAV_PARAM_TYPE_REAL32, 20, 0))


def test_happy_path_reads_mapped_channel():
    hs = Handshake(1, 1, 20000)
    first = hs.poll(0.0)
    kinds = sorted(m.get_type() for m in first)
    assert kinds == ["COMMAND_LONG", "PARAM_REQUEST_READ"]
    cmd = next(m for m in first if m.get_type() == "COMMAND_LONG")
    assert cmd.command == 511 and cmd.param1 == 30 and cmd.param2 == 20000
    hs.on_message(_from_ap(d.MAVLink_command_ack_message(511, d.MAV_RESULT_ACCEPTED, 0, 0, 255, 191)), 0.1)
    follow = hs.on_message(_pv("RCMAP_ROLL", 2), 0.1)
    assert sorted(m.param_id for m in follow) == ["RC2_MAX", "RC2_MIN", "RC2_REVERSED", "RC2_TRIM"]
    for n, v in (("RC2_MIN", 1000), ("RC2_TRIM", 1520), ("RC2_MAX", 2000), ("RC2_REVERSED", 1)):
        hs.on_message(_pv(n, v), 0.2)
    assert hs.done and hs.interval_result == d.MAV_RESULT_ACCEPTED
    rc = hs.result()
    assert rc.roll_channel == 2
    assert (rc.rc_map.min_pwm, rc.rc_map.trim_pwm, rc.rc_map.max_pwm, rc.rc_map.reversed) == (1000, 1520, 2000, True)


def test_retries_then_fails_on_missing_param():
    hs = Handshake(1, 1, 20000, retry_s=1.0, max_tries=3)
    sent = 0
    for t in range(10):
        sent += sum(1 for m in hs.poll(float(t)) if m.get_type() == "PARAM_REQUEST_READ")
    assert sent == 3 and hs.failed and "RCMAP_ROLL" in hs.failed


def test_unacknowledged_interval_is_a_warning_not_a_failure():
    hs = Handshake(1, 1, 20000, retry_s=1.0, max_tries=2)
    hs.poll(0.0)
    hs.on_message(_pv("RCMAP_ROLL", 1), 0.0)
    for n, v in (("RC1_MIN", 1100), ("RC1_TRIM", 1500), ("RC1_MAX", 1900), ("RC1_REVERSED", 0)):
        hs.on_message(_pv(n, v), 0.0)
    for t in range(1, 5):
        hs.poll(float(t))
    assert hs.done and hs.interval_result is None
    assert any("COMMAND_ACK" in w for w in hs.warnings)


def test_ignores_other_systems():
    hs = Handshake(1, 1, 20000)
    a, b = Codec(7, 1), Codec(255, 191)
    foreign = b.feed(a.encode(d.MAVLink_param_value_message(b"RCMAP_ROLL", 3, 9, 1, 0)))[0].msg
    hs.on_message(foreign, 0.0)
    assert "RCMAP_ROLL" not in hs.params


def test_nonfinite_or_impossible_values_are_ignored():
    hs = Handshake(1, 1, 20000)
    hs.poll(0.0)
    hs.on_message(_pv("RCMAP_ROLL", float("nan")), 0.0)
    hs.on_message(_pv("RCMAP_ROLL", 40), 0.0)
    assert "RCMAP_ROLL" not in hs.params and len(hs.warnings) == 2
    hs.on_message(_pv("RCMAP_ROLL", 1), 0.0)
    hs.on_message(_pv("RC1_MIN", float("inf")), 0.0)
    assert "RC1_MIN" not in hs.params
