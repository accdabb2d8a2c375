"""Handshake: 511 requests, the RC mapping, the ground station ids of 4.6 and 4.7, the override rules,
retries on the time argument, failure after max tries, refusals that name the parameter and the fix."""

import pytest

from companion.handshake import Handshake
from protocol.codec import Codec
from protocol.mavlink import dialect as d

RULES_47 = {"MAV_GCS_SYSID": 255, "MAV_GCS_SYSID_HI": 0, "RC_OPTIONS": 0, "RC_OVERRIDE_TIME": 3.0}
RULES_46 = {"SYSID_MYGCS": 255, "RC_OPTIONS": 0, "RC_OVERRIDE_TIME": 3.0}
RC1 = {"RCMAP_ROLL": 1, "RC1_MIN": 1100, "RC1_TRIM": 1500, "RC1_MAX": 1900, "RC1_REVERSED": 0}


def _from_ap(msg):
    """Give ``msg`` the autopilot's header by sending it through a real codec."""
    a, b = Codec(1, 1), Codec(255, 191)
    return b.feed(a.encode(msg))[0].msg


def _pv(name, value):
    return _from_ap(d.MAVLink_param_value_message(name.encode(), value, d.MAV_PARAM_TYPE_REAL32, 20, 0))


def _ack():
    return _from_ap(d.MAVLink_command_ack_message(511, d.MAV_RESULT_ACCEPTED, 0, 0, 255, 191))


def _autopilot(hs, params, t=0.0, rounds=10):
    """Answer every PARAM_REQUEST_READ the handshake sends with ``params`` (unknown names: silence)."""
    out = hs.poll(t)
    for _ in range(rounds):
        nxt = []
        for m in out:
            if m.get_type() == "PARAM_REQUEST_READ":
                name = m.param_id
                if name in params:
                    nxt += hs.on_message(_pv(name, params[name]), t)
            elif m.get_type() == "COMMAND_LONG":
                nxt += hs.on_message(_ack(), t)
        out = nxt
        if not out:
            break
    return hs


def test_happy_path_reads_mapped_channel():
    hs = Handshake(1, 1, 20000)
    first = hs.poll(0.0)
    cmd = [m for m in first if m.get_type() == "COMMAND_LONG"]
    assert len(cmd) == 1 and cmd[0].command == 511 and cmd[0].param1 == 30 and cmd[0].param2 == 20000
    asked = {m.param_id for m in first if m.get_type() == "PARAM_REQUEST_READ"}
    assert asked == {"RCMAP_ROLL", "RC_OPTIONS", "RC_OVERRIDE_TIME", "SYSID_MYGCS", "MAV_GCS_SYSID"}
    hs.on_message(_ack(), 0.1)
    follow = hs.on_message(_pv("RCMAP_ROLL", 2), 0.1)
    assert {"RC2_MAX", "RC2_MIN", "RC2_REVERSED", "RC2_TRIM"} <= {m.param_id for m in follow}
    for n, v in (("RC2_MIN", 1000), ("RC2_TRIM", 1520), ("RC2_MAX", 2000), ("RC2_REVERSED", 1), *RULES_47.items()):
        hs.on_message(_pv(n, v), 0.2)
    assert hs.done and hs.interval_result == d.MAV_RESULT_ACCEPTED
    rc = hs.result()
    assert rc.roll_channel == 2
    assert (rc.rc_map.min_pwm, rc.rc_map.trim_pwm, rc.rc_map.max_pwm, rc.rc_map.reversed) == (1000, 1520, 2000, True)
    assert hs.refusals() == []


@pytest.mark.parametrize("rules, param", [(RULES_46, "SYSID_MYGCS"), (RULES_47, "MAV_GCS_SYSID")])
def test_whichever_gcs_id_parameter_answers_decides(rules, param):
    hs = _autopilot(Handshake(1, 1, 20000), {**RC1, **rules})
    assert hs.done, hs._wanted_params()
    assert hs.gcs_ids().param == param and hs.gcs_ids().allows(255)
    # the name the autopilot does not have is no longer asked for
    assert not any(m.get_type() == "PARAM_REQUEST_READ" for m in hs.poll(5.0))


def test_4_7_range_admits_our_own_id():
    rules = {**RULES_47, "MAV_GCS_SYSID": 245, "MAV_GCS_SYSID_HI": 255}
    assert _autopilot(Handshake(1, 1, 20000, sysid=250), {**RC1, **rules}).refusals() == []
    (r,) = _autopilot(Handshake(1, 1, 20000, sysid=200), {**RC1, **rules}).refusals()
    assert r.param == "MAV_GCS_SYSID" and "200" in r.problem and "MAV_GCS_SYSID_HI=255" in r.problem
    assert "--sysid 245" in r.fix and "MAV_GCS_SYSID=200" in r.fix


@pytest.mark.parametrize("rules, param, fix", [
    ({**RULES_46, "SYSID_MYGCS": 254}, "SYSID_MYGCS", "--sysid 254"),
    ({**RULES_47, "RC_OPTIONS": 2 | 32}, "RC_OPTIONS", "RC_OPTIONS=32"),
    ({**RULES_47, "RC_OVERRIDE_TIME": 0.0}, "RC_OVERRIDE_TIME", "RC_OVERRIDE_TIME=3"),
    ({**RULES_47, "RC_OVERRIDE_TIME": 0.03}, "RC_OVERRIDE_TIME", "faster --rate"),
])
def test_refusals_name_the_parameter_and_the_fix(rules, param, fix):
    hs = _autopilot(Handshake(1, 1, 20000, period_s=0.02), {**RC1, **rules})
    assert hs.done
    (r,) = hs.refusals()
    assert r.param == param and fix in r.fix
    assert r.text().startswith(param + "=")
    assert set(r.as_dict()) == {"param", "value", "problem", "fix"}


def test_override_time_that_never_expires_is_a_warning():
    hs = _autopilot(Handshake(1, 1, 20000), {**RC1, **RULES_47, "RC_OVERRIDE_TIME": -1.0})
    assert hs.done and hs.refusals() == []
    assert "never time out" in hs.check_warnings()[0]


def test_extra_intervals_are_requested_one_at_a_time():
    hs = Handshake(1, 1, 20000, extra_intervals_us={d.MAVLINK_MSG_ID_RC_CHANNELS: 50000})
    first = [m for m in hs.poll(0.0) if m.get_type() == "COMMAND_LONG"]
    assert [m.param1 for m in first] == [30]
    nxt = [m for m in hs.on_message(_ack(), 0.0) if m.get_type() == "COMMAND_LONG"]
    assert [(m.param1, m.param2) for m in nxt] == [(65, 50000)]
    hs.on_message(_ack(), 0.0)
    assert hs.interval_results == {30: 0, 65: 0}


def test_retries_then_fails_on_missing_param():
    hs = Handshake(1, 1, 20000, retry_s=1.0, max_tries=3)
    sent = 0
    for t in range(10):
        sent += sum(1 for m in hs.poll(float(t)) if m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "RCMAP_ROLL")
    assert sent == 3 and hs.failed and "RCMAP_ROLL" in hs.failed


def test_no_gcs_id_parameter_at_all_fails_naming_both():
    hs = Handshake(1, 1, 20000, retry_s=1.0, max_tries=2)
    params = {**RC1, "RC_OPTIONS": 0, "RC_OVERRIDE_TIME": 3.0}
    for t in range(6):
        _autopilot(hs, params, t=float(t))
    assert hs.failed and "SYSID_MYGCS" in hs.failed and "MAV_GCS_SYSID" in hs.failed


def test_unacknowledged_interval_is_a_warning_not_a_failure():
    hs = Handshake(1, 1, 20000, retry_s=1.0, max_tries=2)
    hs.poll(0.0)
    for n, v in {**RC1, **RULES_47}.items():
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
