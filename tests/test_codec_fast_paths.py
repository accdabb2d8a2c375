"""The codec's fast paths frame and unframe exactly as pymavlink does.

Oracle: pymavlink itself. For every numeric message type of the dialect (no arrays, no strings:
what the fast paths take), with random field values, zeros (MAVLink 2 trims a payload's trailing
zeros) and awkward floats, :meth:`Codec.encode` must give ``msg.pack(mav)``'s bytes and leave the
same state on the message, and :meth:`Codec._decode_fast` must give ``mav.decode``'s message object:
fields, header, CRC and buffers. What the fast paths do not take (a bad CRC, signed frames, arrays,
strings) must still reach pymavlink, and be reported as before.
"""

from __future__ import annotations

import math
import random
import struct

import pytest

from protocol import codec as codec_mod
from protocol.codec import Codec
from protocol.mavlink import dialect

_CLASSES = sorted((c for c in dialect.mavlink_map.values()), key=lambda c: c.id)
_NUMERIC = [c for c in _CLASSES if codec_mod._Layout.of(c) is not None]
_OTHER = [c for c in _CLASSES if codec_mod._Layout.of(c) is None]

_INT = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
        "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1),
        "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255)}
_AWKWARD = [float("nan"), float("inf"), -float("inf"), -0.0, 1e-300, 3.4e38, 0.0]


def _value(rng: random.Random, ftype: str, kind: int) -> object:
    if kind == 0:  # all zeros: the payload trimmed to one byte
        return 0.0 if ftype in ("float", "double") else 0
    if ftype in ("float", "double"):
        return rng.choice(_AWKWARD) if kind == 2 else rng.uniform(-1e4, 1e4)
    lo, hi = _INT[ftype]
    return rng.choice([0, lo, hi, rng.randint(lo, hi)]) if kind == 2 else rng.randint(lo, hi)


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b) or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def _state(m: dialect.MAVLink_message) -> dict[str, object]:
    h = m._header
    return {"type": m.get_type(), "payload": bytes(m._payload), "msgbuf": bytes(m._msgbuf),
            "msgbuf_type": type(m._msgbuf), "crc": m._crc, "signed": m._signed, "link_id": m._link_id,
            "header": (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem, h.srcComponent)}


def _fields(m: dialect.MAVLink_message) -> list[object]:
    return [getattr(m, f) for f in m.fieldnames]


@pytest.mark.parametrize("cls", _NUMERIC, ids=lambda c: c.msgname)
def test_encode_gives_pymavlinks_bytes_and_state(cls: type) -> None:
    rng = random.Random(cls.id)
    ours = Codec(7, 191)
    ref = dialect.MAVLink(None, srcSystem=7, srcComponent=191)
    for i in range(9):
        args = [_value(rng, t, i % 3) for t in cls.fieldtypes]
        try:
            want = bytes(cls(*args).pack(ref))
        except Exception:  # a value pymavlink's own struct refuses
            ours.mav.seq = ref.seq = (ref.seq + 1) % 256
            continue
        ref.seq = (ref.seq + 1) % 256
        m = cls(*args)
        got = ours.encode(m)
        assert got == want, f"{cls.msgname} #{i}: {got.hex()} != {want.hex()}"
        st = _state(m)
        assert st["msgbuf"] == want and st["msgbuf_type"] is bytearray
        assert st["payload"] == want[10:-2] and st["crc"] == struct.unpack("<H", want[-2:])[0]
        assert st["header"] == (cls.id, 0, 0, want[1], want[4], 7, 191)
        assert ours.seq == ref.seq


@pytest.mark.parametrize("cls", _NUMERIC, ids=lambda c: c.msgname)
def test_decode_gives_pymavlinks_message(cls: type) -> None:
    rng = random.Random(cls.id + 1)
    ref = dialect.MAVLink(None, srcSystem=42, srcComponent=1)
    ref.robust_parsing = True
    for i in range(9):
        args = [_value(rng, t, i % 3) for t in cls.fieldtypes]
        try:
            raw = bytes(cls(*args).pack(ref))
        except Exception:
            continue
        ref.seq = (ref.seq + 7) % 256
        want = ref.decode(bytearray(raw))
        got = Codec._decode_fast(bytearray(raw))
        assert got is not None, f"{cls.msgname}: the fast path refused a good frame"
        assert type(got) is type(want)
        assert all(_same(a, b) for a, b in zip(_fields(got), _fields(want), strict=True)), (
            f"{cls.msgname}: {_fields(got)} != {_fields(want)}")
        assert _state(got) == _state(want)
        # every attribute pymavlink's object has, and no other (the header compared above by value)
        va, vb = dict(vars(got)), dict(vars(want))
        va.pop("_header"), vb.pop("_header")
        assert set(va) == set(vb), set(va) ^ set(vb)
        assert all(_same(va[k], vb[k]) if k in cls.fieldnames else va[k] == vb[k] for k in va), cls.msgname
        assert got.get_srcSystem() == 42 and got.get_seq() == raw[4]
        # and through the codec's front door: one good frame, counted as pymavlink's path counts it
        c = Codec(255, 190)
        frames = c.feed(raw)
        assert len(frames) == 1 and frames[0].ok and frames[0].raw == raw
        assert c.counters.frames_ok == 1 and c.mav.total_packets_received == 1


def test_a_bad_crc_is_left_to_pymavlink_and_reported_as_before() -> None:
    raw = bytearray(Codec(1, 1).encode(dialect.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    raw[-1] ^= 0x55
    assert Codec._decode_fast(bytearray(raw)) is None
    c = Codec(255, 190)
    frames = c.feed(bytes(raw))
    assert len(frames) == 1 and not frames[0].ok and "crc" in (frames[0].error or "").lower()
    assert c.counters.bad_crc == 1 and c.counters.frames_ok == 0


def test_an_unknown_id_is_left_to_pymavlink() -> None:
    raw = bytearray(Codec(1, 1).encode(dialect.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    raw[7], raw[8], raw[9] = 0xFF, 0xFF, 0x00  # an id no dialect message has
    assert Codec._decode_fast(raw) is None
    c = Codec(255, 190)
    frames = c.feed(bytes(raw))
    assert c.counters.unknown_id == 1 and frames[0].error and "unknown message id" in frames[0].error


@pytest.mark.parametrize("name", ["PARAM_VALUE", "PARAM_SET", "STATUSTEXT", "GPS_RTCM_DATA"])
def test_types_with_arrays_or_strings_take_pymavlinks_path(name: str) -> None:
    cls = dialect.mavlink_map[getattr(dialect, f"MAVLINK_MSG_ID_{name}")]
    assert codec_mod._Layout.of(cls) is None and cls in _OTHER
    args = [b"RC1_MIN" if t == "char" else ([1] * n if n else 1)
            for t, n in zip(cls.fieldtypes, [dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=False))[f]
                                             for f in cls.fieldnames], strict=True)]
    ref = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = Codec(1, 1).encode(cls(*args))
    assert raw == bytes(cls(*args).pack(ref))
    assert Codec._decode_fast(bytearray(raw)) is None
    frames = Codec(255, 190).feed(raw)
    assert frames[0].ok and frames[0].msg.get_type() == name


def test_signed_frames_take_pymavlinks_path_both_ways() -> None:
    key = bytes(range(32))
    a, b = Codec(1, 1), Codec(255, 190)
    a.setup_signing(key, link_id=3, timestamp=1_000_000)
    b.setup_signing(key, link_id=0, timestamp=1_000_000)
    raw = a.encode(dialect.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    assert raw[2] & dialect.MAVLINK_IFLAG_SIGNED and len(raw) == raw[1] + 12 + 13
    frames = b.feed(raw)
    assert frames[0].ok and frames[0].msg.get_signed() and frames[0].msg.get_link_id() == 3
    frames = b.feed(raw)  # the same signature again: a replay, refused by the signing check
    assert not frames[0].ok and b.counters.replay_rejected == 1
