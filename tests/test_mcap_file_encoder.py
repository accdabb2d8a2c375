"""The recording's message encoder writes each message exactly as protocol.schema's reference does.

Oracle: :func:`protocol.schema.encode_message_json` (byte equality), over every message type of
the dialect with random field values, decoded from their own packed bytes as the writer decodes
them, plus the awkward values (NaN, infinities, -0.0, text with quotes, control and non-ASCII bytes).
"""

from __future__ import annotations

import math
import random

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
