"""The recording's message encoder writes each message exactly as protocol.schema's reference does.

Oracle: :func:`protocol.schema.encode_message_json` (byte equality), over every message type of
the dialect with random field values, decoded from their own packed bytes as the writer decodes
them, plus the awkward values (NaN, infinities, -0.0, text with quotes, control and non-ASCII bytes).
"""

from __future__ import annotations

import math
import random
import struct

import pytest

from companion.mcap_file import _message_encoder
from protocol.codec import Codec
from protocol.mavlink import dialect
from protocol.schema import encode_message_json

_CLASSES = sorted((c for c in vars(dialect).values() if isinstance(c, type) and issubclass(c, dialect.MAVLink_message)
                   and c is not dialect.MAVLink_message and getattr(c, "id", None) is not None
                   and getattr(c, "fieldnames", None) is not None), key=lambda c: c.id)

_INT = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
        "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1),
        "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255)}
_AWKWARD = [float("nan"), float("inf"), -float("inf"), -0.0, 1e-300, 3.4e38]


def _value(rng: random.Random, ftype: str, alen: int, awkward: bool) -> object:
    def one() -> object:
        if ftype in ("float", "double"):
            return rng.choice(_AWKWARD) if awkward else rng.uniform(-1e4, 1e4)
        lo, hi = _INT[ftype]
        return rng.randint(lo, hi)
    if ftype == "char":
        text = rng.choice([b"", b"RC1_MIN", b'q"uote\\', b"\x01ctl\x7f", "é°".encode()])
        return text[: alen or 1]
    return [one() for _ in range(alen)] if alen else one()


def _messages(cls: type, n: int) -> list[object]:
    rng = random.Random(cls.id)
    a, b = Codec(1, 1), Codec(255, 191, datagram=True)
    alen = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=False))
    out = []
    for i in range(n):
        args = [_value(rng, t, alen[f], awkward=i % 3 == 2) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=False)]
        try:
            raw = a.encode(cls(*args))
        except Exception:  # a field this generator cannot fill (pymavlink's own packing rules)
            continue
        frames = b.feed(raw)
        if frames and frames[0].msg is not None:
            out.append(frames[0].msg)
    return out


@pytest.mark.parametrize("cls", _CLASSES, ids=lambda c: c.msgname)
def test_encoder_matches_the_reference_byte_for_byte(cls):
    msgs = _messages(cls, 6)
    if not msgs:
        pytest.skip(f"{cls.msgname}: no message packed")
    enc = _message_encoder(msgs[0])
    for m in msgs:
        assert enc(m) == encode_message_json(m)


def test_awkward_values_take_the_reference_path():
    a, b = Codec(1, 1), Codec(255, 191, datagram=True)
    good = b.feed(a.encode(dialect.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, -0.0, 1.0)))[0].msg
    enc = _message_encoder(good)
    for v in (math.nan, math.inf, -math.inf):
        m = b.feed(a.encode(dialect.MAVLink_attitude_message(2, v, 0.2, 0.3, 0.0, 0.0, 0.0)))[0].msg
        assert enc(m) == encode_message_json(m)
        assert b'"roll":null' in enc(m)


@pytest.mark.parametrize("record", [
    {"tick": 1, "t_s": 0.02, "mode": "ENGAGED", "terms": {"p": 0.1, "i": -0.0}, "stepped": True, "latency_ns": None},
    {"terms": {"u_ff": math.nan, "held": 1.0}, "x": math.inf},  # non-finite: null
    {"a": (1, 2.5), "b": b"\x01\x02", "c": [1e-300, -3.4e38]},
    {"augmented_rad": math.nan, "envelope": {"bank": 0.5, "inner": {"x": -math.inf}}, "ok": True},  # as a tick has
    {"l": [1.0, math.nan], "d": {"e": math.nan}},  # a NaN in a list: the reference's path
])
def test_json_records_are_written_as_the_reference_writes_them(tmp_path, record):
    import numpy as np
    from mcap.reader import make_reader

    from companion.mcap_file import RecordingFile
    from protocol import recording

    records = [record, {**record, "np": np.float64(0.25), "n": np.int64(3), "arr": np.arange(3)}]
    with RecordingFile(str(tmp_path / "r.mcap"), library="test") as f:
        for i, r in enumerate(records):
            f.json_record("companion/control", r, 1000 + i)
    with open(tmp_path / "r.mcap", "rb") as fh:
        got = [m.data for _s, _c, m in make_reader(fh).iter_messages()]
    assert got == [recording.json_body(r) for r in records]


def _wire_samples() -> list[bytes]:
    from protocol.signing import signing_timestamp

    v2, v1 = Codec(1, 1), Codec(1, 1)
    v1.mav.WIRE_PROTOCOL_VERSION = "1.0"
    signed = Codec(1, 1)
    signed.setup_signing(b"k" * 32, link_id=1, timestamp=signing_timestamp(1.7e9), allow_unsigned=True)
    att = dialect.MAVLink_attitude_message(1234, 0.1, float("nan"), 0.3, 0.0, 0.0, 0.0)
    ov = dialect.MAVLink_rc_channels_override_message(1, 1, *([1500] + [65535] * 17))
    text = dialect.MAVLink_statustext_message(4, b"hello", 0, 0)
    good = [v2.encode(att), v2.encode(ov), v2.encode(text), signed.encode(att)]
    try:
        good.append(v1.mav.heartbeat_encode(1, 3, 0, 0, 4, 3).pack(v1.mav))
    except Exception:  # pragma: no cover - a pymavlink without MAVLink 1 packing
        pass
    bad_crc = bytearray(good[0])
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good[0])
    unknown[7] = 0xEE  # a message id nobody defines (the CRC is then wrong too)
    flags = bytearray(good[0])
    flags[2] = 0x02  # an incompatibility flag no parser accepts
    return [*good, bytes(bad_crc), bytes(unknown), bytes(flags), good[0] + good[1], good[0][:-3], b"\xfd\x01"]


def test_direct_decoding_records_what_the_parser_would(tmp_path, monkeypatch):
    """Oracle: the same frames recorded through the parser alone (``_one_frame`` turned off)."""
    from mcap.reader import make_reader

    from companion.mcap_file import RecordingFile

    def record(path, direct: bool) -> list[tuple[str, bytes, int]]:
        with RecordingFile(str(path), library="test") as f:
            if not direct:
                monkeypatch.setattr(f, "_one_frame", lambda raw: None)
            for i, raw in enumerate(_wire_samples()):
                frames = f.frame("rx", raw, 1000 + i)
                if frames is not None and not any(fr.msg is not None for fr in frames):
                    f.rejected("undecodable frame", raw, 1000 + i)
        with open(path, "rb") as fh:
            return [(c.topic, m.data, m.publish_time) for _s, c, m in make_reader(fh).iter_messages()]

    direct, parsed = record(tmp_path / "d.mcap", True), record(tmp_path / "p.mcap", False)
    assert direct == parsed
    assert any(t == "mavlink/rx/ATTITUDE" for t, _, _ in direct)


def test_the_fast_message_adder_writes_the_file_mcap_writes(tmp_path):
    # oracle: mcap's own Writer.add_message; the same calls through both make the same bytes, over
    # several chunks (each closed by size or by a flush), interleaved channels, metadata and times
    # that go backwards
    import random

    from mcap.writer import CompressionType, Writer

    from companion.mcap_file import _message_adder

    rng = random.Random(7)
    calls = [(rng.randrange(3), 10_000 + i * 20 - rng.randrange(60), rng.randbytes(rng.randrange(1, 300)),
              rng.choice([0, 5_000 + i])) for i in range(3000)]
    files = []
    for fast in (False, True):
        path = tmp_path / f"{fast}.mcap"
        with open(path, "wb") as fh:
            w = Writer(fh, chunk_size=16 * 1024, compression=CompressionType.ZSTD)
            w.start(profile="", library="test")
            sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
            ids = [w.register_channel(topic=f"t{i}", message_encoding="json", schema_id=sid) for i in range(3)]
            if fast:
                assert _message_adder(w).__name__ == "add"  # the fast path, not the public method's wrapper
            add = _message_adder(w) if fast else (lambda c, t, d, p, w=w: w.add_message(channel_id=c, log_time=t, data=d,
                                                                                        publish_time=p))
            for n, (ch, t, data, pub) in enumerate(calls):
                add(ids[ch], t, data, pub)
                if n % 700 == 0:
                    w.flush()
                if n == 1500:
                    w.add_metadata("m", {"k": "v"})
            w.finish()
        files.append(path.read_bytes())
    assert files[0] == files[1]


def _record_frames(path, raws: list[bytes], fast: bool, errors: list[int]) -> int:
    """``raws`` recorded as the writer process records them: :meth:`RecordingFile.frame_fast` first
    when ``fast``, else (and where it declines) :meth:`RecordingFile.frame`; how many took the fast path."""
    from companion.mcap_file import RecordingFile

    taken = 0
    with RecordingFile(str(path), library="test") as f:
        for i, raw in enumerate(raws):
            direction = "tx" if i % 5 == 4 else "rx"
            try:  # a random time_usec past 2**64 ns: the writer counts the error and goes on
                if fast and f.frame_fast(direction, raw, 1000 + i):
                    taken += 1
                    continue
                frames = f.frame(direction, raw, 1000 + i)
                if frames is not None and not any(fr.msg is not None for fr in frames):
                    f.rejected("undecodable frame", raw, 1000 + i)
            except struct.error:
                errors.append(i)
    return taken


def test_the_fast_frame_path_writes_the_file_the_parser_path_writes(tmp_path):
    """Oracle: the same frames through :meth:`RecordingFile.frame` alone (pymavlink's decode and the
    message object's encoder). Every message type of the dialect with random values (MAVLink 2
    trims their payloads' trailing zeros), awkward floats, and the malformed, signed, MAVLink 1 and
    unknown frames of ``_wire_samples``, interleaved: the two files are the same bytes."""
    a = Codec(7, 191)  # a source system unlike its component
    raws: list[bytes] = []
    for cls in _CLASSES:
        for m in _messages(cls, 4):
            raws += [a.encode(m)] * 2  # a sequence number that moves
    zeros = a.encode(dialect.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # all trimmed: no time
    raws += [zeros, *_wire_samples()]
    raws += [r for r in raws[:200]]  # each type's channel again, after every other type's
    fast, ref = tmp_path / "fast.mcap", tmp_path / "ref.mcap"
    errors_fast: list[int] = []
    errors_ref: list[int] = []
    taken = _record_frames(fast, raws, True, errors_fast)
    assert _record_frames(ref, raws, False, errors_ref) == 0
    assert errors_fast == errors_ref
    assert fast.read_bytes() == ref.read_bytes()
    assert taken > len(raws) // 3  # the numeric types' frames (most of a flight's) did take it


def test_the_fast_frame_path_checks_the_length_and_the_crc():
    import tempfile

    from companion.mcap_file import RecordingFile

    a = Codec(1, 1)
    good = a.encode(dialect.MAVLink_attitude_message(1234, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    bad_crc = bytearray(good)
    bad_crc[12] ^= 0x01  # a payload byte
    short = good[:-1]
    with tempfile.TemporaryDirectory() as tmp, RecordingFile(tmp + "/x.mcap", library="test") as f:
        assert f.frame_fast("rx", good, 1)
        assert not f.frame_fast("rx", bytes(bad_crc), 2)
        assert not f.frame_fast("rx", short, 3)
        assert f.stats["written"] == 2  # the good frame's raw and JSON records, nothing of the others
