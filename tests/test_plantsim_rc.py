"""plantsim.rc against its rules written out plainly: override values, their application, their age.

The oracles are the rules of the module docstring spelled out one channel at a time (as the module
itself once did), fed with random values that are mostly the sentinels.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from plantsim.rc import RcOverrides, override_values
from protocol.codec import Codec
from protocol.mavlink import dialect

_SENTINELS = [0, 65535, 65534, 1, 1100, 1500, 1900, 3000]
_FIELDS = [f"chan{i}_raw" for i in range(1, 19)]


def _apply_by_the_rules(value: list[int], time_us: list[int], values: list[int], now_us: int) -> None:
    """Channels 1-8: 65535 leaves, else set (0 releases); 9-18: 0 and 65535 leave, 65534 releases,
    else set; only 1-16 exist."""
    for i, v in enumerate(values[:18]):
        ch = i + 1
        if ch <= 8:
            if v == 65535:
                continue
            new = v
        else:
            if v in (0, 65535):
                continue
            new = 0 if v == 65534 else v
        if ch <= 16:
            value[ch] = new
            time_us[ch] = now_us


def _random_values(rng: np.random.Generator) -> list[int]:
    n = int(rng.choice([18, 18, 18, 8, 12, 0]))  # a short sequence too
    return [int(rng.choice(_SENTINELS)) for _ in range(n)]


def test_apply_follows_the_channel_rules() -> None:
    rng = np.random.default_rng(4)
    rc = RcOverrides()
    value, time_us = [0] * 17, [0] * 17
    for k in range(3000):
        values = _random_values(rng)
        now = 1000 * k
        rc.apply(values, now)
        _apply_by_the_rules(value, time_us, values, now)
        assert [rc.raw(ch) for ch in range(17)] == [0] + value[1:]
        assert [rc.expiry_us(ch, 1.0) for ch in range(1, 17)] == [
            None if value[ch] == 0 else time_us[ch] + 1_000_000 for ch in range(1, 17)
        ]


@pytest.mark.parametrize("timeout_s", [-1.0, 0.0, -0.0, 0.001, 0.05, 3.0])
def test_any_in_force_is_any_channel_in_force(timeout_s: float) -> None:
    rng = np.random.default_rng(5)
    rc = RcOverrides()
    now = 0
    for _ in range(2000):
        if rng.random() < 0.5:
            rc.apply(_random_values(rng), now)
        elif rng.random() < 0.05:
            rc.clear()
        now += int(rng.integers(0, 40_000))
        expected = any(rc.pwm(ch, now, timeout_s) is not None for ch in range(1, 17))
        assert rc.any_in_force(now, timeout_s) is expected


def test_override_values_of_a_decoded_message() -> None:
    rng = np.random.default_rng(6)
    peer = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    codec = Codec(1, 1)
    for _ in range(200):
        chans = [int(rng.choice(_SENTINELS)) for _ in range(18)]
        msg = dialect.MAVLink_rc_channels_override_message(1, 1, *chans)
        (frame,) = codec.feed(bytes(msg.pack(peer)))
        got = override_values(frame.msg)
        assert got == chans and all(type(v) is int for v in got)


@pytest.mark.parametrize(
    "fields",
    [
        {},  # nothing: every channel 0
        {"chan1_raw": 1600},  # the rest missing
        dict.fromkeys(_FIELDS, None),
        {**dict.fromkeys(_FIELDS, 1500.7), "chan3_raw": 0.0},
        {**dict.fromkeys(_FIELDS, 1500), "chan2_raw": "1700", "chan4_raw": ""},
        {**dict.fromkeys(_FIELDS, 1500), "chan5_raw": True},
        {**dict.fromkeys(_FIELDS, 1500), "chan1_raw": -5, "chan2_raw": 70000, "chan3_raw": 2**70},
        {**dict.fromkeys(_FIELDS, np.uint16(1500)), "chan6_raw": np.int64(0)},
    ],
)
def test_override_values_of_odd_objects(fields: dict[str, object]) -> None:
    msg = types.SimpleNamespace(**fields)
    expected = [int(getattr(msg, name, 0) or 0) for name in _FIELDS]  # type: ignore[call-overload]
    got = override_values(msg)
    assert got == expected and all(type(v) is int for v in got)


@pytest.mark.parametrize(("bad", "error"), [("x", ValueError), (float("nan"), ValueError),
                                            (float("inf"), OverflowError), (object(), TypeError)])
def test_override_values_refuses_what_is_not_a_number(bad: object, error: type[Exception]) -> None:
    msg = types.SimpleNamespace(**{**dict.fromkeys(_FIELDS, 1500), "chan7_raw": bad})
    with pytest.raises(error):
        override_values(msg)
