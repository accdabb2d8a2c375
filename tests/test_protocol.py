"""protocol: PWM mapping, codec datagram discipline and counters, JSON schema of every message we use."""

import json
import math

import jsonschema
import pytest

from protocol.codec import Codec
from protocol.errors import ConfigError
from protocol.mavlink import dialect as d
from protocol.pwm import RcChannelMap
from protocol.schema import encode_message_json, json_schema_for


def test_pwm_mapping_design_section5():
    m = RcChannelMap(1100, 1500, 1900)
    assert m.pwm_from_norm(0.0) == 1500
    assert m.pwm_from_norm(1.0) == 1900
    assert m.pwm_from_norm(-1.0) == 1100
    assert m.pwm_from_norm(0.5) == 1700
    assert m.pwm_from_norm(2.0) == 1900  # clipped
    # asymmetric trim: each half scales on its own (TRIM + u (MAX-TRIM), TRIM + u (TRIM-MIN))
    a = RcChannelMap(1000, 1400, 2000)
    assert a.pwm_from_norm(0.5) == 1700
    assert a.pwm_from_norm(-0.5) == 1200
    for pwm in range(1000, 2001, 7):
        assert a.pwm_from_norm(a.norm_from_pwm(pwm)) == pwm


def test_pwm_reversed_flips_sign():
    m = RcChannelMap(1100, 1500, 1900, reversed=True)
    assert m.pwm_from_norm(0.5) == 1300
    assert m.norm_from_pwm(1300) == pytest.approx(0.5)


def test_pwm_rejects_nonsense_calibration():
    with pytest.raises(ConfigError, match="MIN < TRIM < MAX"):
        RcChannelMap(1500, 1500, 1900)


def _att(t=0):
    return d.MAVLink_attitude_message(t, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03)


def test_codec_round_trip_and_sequence():
    a, b = Codec(1, 1), Codec(255, 191)
    raws = [a.encode(_att(i)) for i in range(300)]
    frames = [f for r in raws for f in b.feed(r)]
    assert [f.msg.time_boot_ms for f in frames] == list(range(300))
    assert [f.msg.get_seq() for f in frames] == [i % 256 for i in range(300)]
    assert all(f.raw == r for f, r in zip(frames, raws, strict=True))
    assert frames[0].raw[0] == 0xFD  # MAVLink 2


def test_codec_drops_partial_frame_and_recovers():
    a, b = Codec(1, 1), Codec(255, 191)
    good = a.encode(_att(5))
    # a truncated frame at the end of one datagram must not eat the next datagram's frame
    out = b.feed(good[: len(good) // 2])
    assert [f.ok for f in out] == [False]
    assert b.counters.partial_dropped == 1
    out = b.feed(good)
    assert [f.msg.time_boot_ms for f in out if f.ok] == [5]


def test_codec_junk_with_magic_bytes_never_desyncs():
    a, b = Codec(1, 1), Codec(255, 191)
    for junk in (b"\xfd\xff\x00\x00", b"\xfe\x10" + b"\x00" * 3, b"\x00\xfd" * 20, bytes(range(256))):
        b.feed(junk)
        out = b.feed(a.encode(_att(7)))
        assert [f.msg.time_boot_ms for f in out if f.ok] == [7], junk


def test_codec_counts_bad_crc():
    a, b = Codec(1, 1), Codec(255, 191)
    raw = bytearray(a.encode(_att(1)))
    raw[-1] ^= 0x55
    out = b.feed(bytes(raw))
    assert not out[0].ok and b.counters.bad_crc == 1 and b.counters.rejected == 1


@pytest.mark.parametrize("msg", [
    _att(),
    d.MAVLink_heartbeat_message(1, 3, 81, 0, 3, 3),
    d.MAVLink_rc_channels_override_message(1, 1, *([1500] + [65535] * 17)),
    d.MAVLink_param_value_message(b"RC1_MIN", 1100.0, 9, 12, 3),
    d.MAVLink_command_ack_message(511, 0, 0, 0, 0, 0),
    d.MAVLink_statustext_message(4, b"warning text"),
    d.MAVLink_servo_output_raw_message(123, 0, *[1500] * 16),
    d.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, -1, 0, 3, 0, 0, 0, 0),
    d.MAVLink_system_time_message(1_700_000_000_000_000, 1234),
])
def test_json_validates_against_its_schema(msg):
    a, b = Codec(1, 1), Codec(255, 191)
    f = b.feed(a.encode(msg))[0]
    doc = json.loads(encode_message_json(f.msg))
    jsonschema.validate(doc, json_schema_for(f.name))


def test_json_nan_becomes_null_and_still_validates():
    a, b = Codec(1, 1), Codec(255, 191)
    f = b.feed(a.encode(d.MAVLink_attitude_message(1, math.nan, math.inf, 0, 0, 0, 0)))[0]
    doc = json.loads(encode_message_json(f.msg))
    assert doc["roll"] is None and doc["pitch"] is None
    jsonschema.validate(doc, json_schema_for("ATTITUDE"))


def test_jsonable_turns_numpy_values_into_plain_json() -> None:
    import json

    import numpy as np

    from protocol.schema import jsonable

    out = jsonable({"f32": np.float32(1.5), "i64": np.int64(3), "arr": np.array([1.0, np.nan]),
                    "b": np.bool_(True), "f64": np.float64(2.0), "nan": np.float64("nan")})
    assert json.loads(json.dumps(out, allow_nan=False)) == {"f32": 1.5, "i64": 3, "arr": [1.0, None],
                                                           "b": True, "f64": 2.0, "nan": None}


def _datagrams() -> list[bytes]:
    """Whole frames of several kinds, signed and not, and what a link's faults make of them."""
    import random

    from protocol.signing import signing_timestamp

    plain, signed, other_key = Codec(1, 1), Codec(1, 1), Codec(1, 1)
    signed.setup_signing(b"k" * 32, link_id=1, timestamp=signing_timestamp(1.7e9), allow_unsigned=True)
    other_key.setup_signing(b"x" * 32, link_id=1, timestamp=signing_timestamp(1.7e9), allow_unsigned=True)
    msgs = [d.MAVLink_attitude_message(1234, 0.1, math.nan, 0.3, 0.0, 0.0, 0.0),
            d.MAVLink_rc_channels_override_message(1, 1, *([1500] + [65535] * 17)),
            d.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3),
            d.MAVLink_statustext_message(4, b"hello", 0, 0),
            d.MAVLink_param_value_message(b"RC1_MIN", 1100.0, 9, 300, 12)]
    out = [c.encode(m) for m in msgs for c in (plain, signed, other_key)]
    rng = random.Random(3)
    for good in list(out):
        bad = bytearray(good)
        bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)  # one bit flipped anywhere
        out.append(bytes(bad))
        out.append(good[:-1])  # one byte short
        out.append(good + b"\x00")  # one byte long
    unknown = bytearray(out[0])
    unknown[7] = 0xEE
    flags = bytearray(out[0])
    flags[2] = 0x02
    return [*out, bytes(unknown), bytes(flags), out[0] + out[1], b"\xfd\x01", b"", b"\xfe\x09" + bytes(15)]


@pytest.mark.parametrize("require_signing", [False, True])
def test_a_whole_frame_datagram_is_decoded_as_the_byte_wise_parser_decodes_it(require_signing):
    # oracle: the same codec with the one-frame shortcut turned off (every datagram through
    # pymavlink's parse_buffer); the frames, the counters and the parser's state agree after each
    from protocol.signing import signing_timestamp

    fast, slow = Codec(255, 191), Codec(255, 191)
    for c in (fast, slow):
        c.setup_signing(b"k" * 32, link_id=2, timestamp=signing_timestamp(1.7e9), allow_unsigned=not require_signing)
    slow._whole_v2_frame = lambda data: False  # type: ignore[method-assign]
    taken = 0
    for dg in _datagrams() * 2:  # twice: the second time the signed ones are replays
        taken += fast._whole_v2_frame(dg)
        got, want = fast.feed(dg), slow.feed(dg)
        assert [(f.raw, f.error, encode_message_json(f.msg) if f.msg is not None else None) for f in got] == \
               [(f.raw, f.error, encode_message_json(f.msg) if f.msg is not None else None) for f in want]
        assert vars(fast.counters) == vars(slow.counters)
        for k in ("buf", "buf_index", "expected_length", "have_prefix_error", "total_bytes_received",
                  "total_packets_received", "total_receive_errors"):
            assert getattr(fast.mav, k) == getattr(slow.mav, k), k
        assert fast.mav.signing.stream_timestamps == slow.mav.signing.stream_timestamps
    assert taken > 40  # the shortcut was taken for most of them
