"""MAVLink 2 signing: key parsing as MAVProxy does it, rejection reasons counted, replay window."""

import hashlib
import struct

import pytest

from protocol.codec import Codec
from protocol.errors import ConfigError
from protocol.mavlink import dialect as d
from protocol.signing import key_fingerprint, key_from_text, load_key, signing_timestamp

KEY = key_from_text("correct horse battery staple")
T0 = signing_timestamp(1.8e9)


def _hb():
    return d.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)


def _pair():
    a, b = Codec(255, 191), Codec(1, 1)
    a.setup_signing(KEY, link_id=1, timestamp=T0)
    b.setup_signing(KEY, link_id=0, timestamp=T0)
    return a, b


def test_passphrase_is_sha256_like_mavproxy_and_hex_is_literal():
    assert key_from_text("abc") == hashlib.sha256(b"abc").digest()
    hexkey = "00" * 31 + "ff"
    assert key_from_text(hexkey) == bytes(31) + b"\xff"
    with pytest.raises(ConfigError, match="--signing-key"):
        key_from_text("   ")


def test_load_key_from_file_and_env(tmp_path, monkeypatch):
    p = tmp_path / "key"
    p.write_text("secret\n")
    assert load_key(file=str(p)) == hashlib.sha256(b"secret").digest()
    monkeypatch.setenv("RP_TEST_KEY", "secret")
    assert load_key(env="RP_TEST_KEY") == hashlib.sha256(b"secret").digest()
    with pytest.raises(ConfigError, match="--signing-key-file"):
        load_key(file=str(tmp_path / "missing"))
    with pytest.raises(ConfigError, match="not set"):
        load_key(env="RP_TEST_KEY_UNSET_XYZ")
    assert load_key() is None


def test_fingerprint_does_not_reveal_key():
    fp = key_fingerprint(KEY)
    assert len(fp) == 8 and fp not in KEY.hex()


def test_signed_frames_accepted_and_marked():
    a, b = _pair()
    f = b.feed(a.encode(_hb()))[0]
    assert f.ok and f.msg.get_signed() and f.raw[2] & 1


def test_unsigned_badly_signed_and_replayed_are_rejected_and_counted():
    a, b = _pair()
    good = a.encode(_hb())
    assert b.feed(good)[0].ok
    assert b.feed(good)[0].error == "replayed signature timestamp"
    assert b.feed(Codec(255, 191).encode(_hb()))[0].error.startswith("unsigned")
    other = Codec(255, 191)
    other.setup_signing(key_from_text("wrong"), link_id=1, timestamp=T0 + 100)
    assert b.feed(other.encode(_hb()))[0].error == "bad signature"
    c = b.counters
    assert (c.replay_rejected, c.unsigned_rejected, c.bad_signature) == (1, 1, 1)


def test_forged_future_timestamp_does_not_lock_out_the_genuine_stream():
    a, b = _pair()
    forged = bytearray(a.encode(_hb()))
    forged[-12:-6] = struct.pack("<IH", 0xFFFFFFFF, 0xFFFF)
    forged[-6:] = bytes(6)
    assert b.feed(bytes(forged))[0].error == "bad signature"
    assert b.feed(a.encode(_hb()))[0].ok


def test_stale_new_stream_rejected():
    a, b = Codec(255, 191), Codec(1, 1)
    b.setup_signing(KEY, link_id=0, timestamp=T0)
    a.setup_signing(KEY, link_id=3, timestamp=T0 - 61 * 100_000)  # a minute and a bit behind
    assert not b.feed(a.encode(_hb()))[0].ok


def test_signing_clock_only_moves_forward():
    a, _ = _pair()
    a.advance_signing_clock(T0 - 10)
    assert a.mav.signing.timestamp == T0
    a.advance_signing_clock(T0 + 10)
    assert a.mav.signing.timestamp == T0 + 10
