"""Hostile MAVLink input: a seeded generator of bad datagrams and a bounded UDP sender.

Kinds (each datagram is one of them): random bytes, truncated frames, several frames and junk
concatenated, bad CRCs, valid frames from the wrong system or addressed to another, non-finite and
extreme field values, MAVLink 1 frames, unknown message ids. ``send_hostile`` sends them to a
loopback address at a given rate, optionally as a flood; it never targets anything but 127.0.0.0/8.
"""

from __future__ import annotations

import ipaddress
import math
import random
import socket
import struct
import time
from collections import Counter
from collections.abc import Iterator

from protocol.codec import Codec
from protocol.mavlink import dialect as d

__all__ = ["KINDS", "hostile_datagrams", "send_hostile"]

KINDS = (
    "random_bytes",
    "truncated",
    "concatenated",
    "bad_crc",
    "wrong_sysid",
    "wrong_target",
    "nonfinite",
    "extreme",
    "mavlink1",
    "unknown_id",
)

_NAN, _INF = math.nan, math.inf


def _templates(sysid: int, target: int) -> list:
    """Plausible messages both peers take, as a peer with ``sysid`` would send them."""
    chans = [1700] + [65535] * 17
    return [
        d.MAVLink_heartbeat_message(d.MAV_TYPE_FIXED_WING, d.MAV_AUTOPILOT_ARDUPILOTMEGA, 209, 0, 4, 3),
        d.MAVLink_attitude_message(123456, 0.3, 0.0, 0.0, 0.1, 0.0, 0.0),
        d.MAVLink_rc_channels_override_message(target, 1, *chans),
        d.MAVLink_param_request_read_message(target, 1, b"RC1_MIN", -1),
        d.MAVLink_param_set_message(target, 1, b"RC1_MIN", 1000.0, d.MAV_PARAM_TYPE_REAL32),
        d.MAVLink_command_long_message(target, 1, 511, 0, 30, 1000, 0, 0, 0, 0, 0),
        d.MAVLink_command_long_message(target, 1, 176, 0, 1, 5, 0, 0, 0, 0, 0),
        d.MAVLink_set_mode_message(target, 1, 5),
        d.MAVLink_param_value_message(b"RCMAP_ROLL", 3.0, d.MAV_PARAM_TYPE_REAL32, 10, 0),
    ]


def _nonfinite(rng: random.Random, target: int) -> list:
    bad = [_NAN, _INF, -_INF]
    v = rng.choice(bad)
    return [
        d.MAVLink_attitude_message(rng.randrange(1 << 32), v, v, v, v, v, v),
        d.MAVLink_param_set_message(target, 1, b"RC1_MIN", v, d.MAV_PARAM_TYPE_REAL32),
        d.MAVLink_param_set_message(target, 1, b"RC_OVERRIDE_TIME", v, d.MAV_PARAM_TYPE_REAL32),
        d.MAVLink_command_long_message(target, 1, 511, 0, v, v, v, v, v, v, v),
        d.MAVLink_command_long_message(target, 1, 176, 0, v, v, 0, 0, 0, 0, 0),
        d.MAVLink_param_value_message(b"RC1_TRIM", v, d.MAV_PARAM_TYPE_REAL32, 10, 0),
    ]


def _extreme(rng: random.Random, target: int) -> list:
    big = rng.choice([1e30, -1e30, 3.4e38, 1e-45, 7.0, -7.0])
    return [
        d.MAVLink_attitude_message(rng.choice([0, 0xFFFFFFFF]), big, big, big, big, big, big),
        d.MAVLink_param_set_message(target, 1, b"RC1_MAX", big, d.MAV_PARAM_TYPE_REAL32),
        d.MAVLink_param_set_message(target, 1, bytes(rng.randrange(32, 127) for _ in range(16)), 1.0, 9),
        d.MAVLink_command_long_message(target, 1, rng.randrange(65536), 0, big, big, big, big, big, big, big),
        d.MAVLink_param_request_read_message(target, 1, b"", rng.choice([-32768, 32767, 9999])),
        d.MAVLink_heartbeat_message(255, 255, 255, 0xFFFFFFFF, 255, 255),
    ]


def hostile_datagrams(
    n: int,
    *,
    seed: int = 0,
    peer_sysid: int = 255,
    target_sysid: int = 1,
    kinds: tuple[str, ...] = KINDS,
) -> Iterator[tuple[str, bytes]]:
    """``n`` hostile datagrams as (kind, bytes), reproducible from ``seed``.

    ``peer_sysid`` is the system the receiver trusts (its GCS or autopilot): "wrong_sysid" frames come
    from any other id, "wrong_target" frames from the trusted id but addressed to another system,
    "nonfinite" frames from the trusted id with NaN/inf values (which the receiver must refuse by
    value), "bad_crc" frames from the trusted id with a flipped bit. The other kinds come from ids
    neither side trusts. Nothing plausible is ever sent from the trusted id: without signing, a
    receiver cannot tell such a frame from its peer's.
    """
    rng = random.Random(seed)
    stranger = Codec(rng.choice([s for s in range(2, 250) if s not in (peer_sysid, target_sysid)]), 77)
    trusted = Codec(peer_sysid, 190)
    v1 = Codec(stranger.mav.srcSystem, 78)
    for _ in range(n):
        kind = rng.choice(kinds)
        tpl = rng.choice(_templates(peer_sysid, target_sysid))
        if kind == "random_bytes":
            size = rng.randrange(1, 300)
            data = bytes(rng.getrandbits(8) for _ in range(size))
            if rng.random() < 0.5:
                data = bytes([rng.choice([0xFD, 0xFE])]) + data
        elif kind == "truncated":
            raw = stranger.encode(tpl)
            data = raw[: rng.randrange(1, len(raw))]
        elif kind == "concatenated":
            parts = []
            for _j in range(rng.randrange(2, 6)):
                raw = stranger.encode(rng.choice(_templates(peer_sysid, target_sysid)))
                r = rng.random()
                if r < 0.3:
                    raw = raw[: rng.randrange(1, len(raw))]
                elif r < 0.5:
                    raw = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 20))) + raw
                parts.append(raw)
            data = b"".join(parts)
        elif kind == "bad_crc":
            flipped = bytearray(trusted.encode(tpl))
            pos = rng.randrange(1, len(flipped))
            flipped[pos] ^= 1 << rng.randrange(8)
            data = bytes(flipped)
        elif kind == "wrong_sysid":
            data = stranger.encode(tpl)
        elif kind == "wrong_target":
            msg = rng.choice(_templates(peer_sysid, rng.choice([2, 3, 42, 254])))  # 0 is broadcast: legitimate
            if not hasattr(msg, "target_system") or msg.target_system == target_sysid:
                msg = d.MAVLink_rc_channels_override_message(42, 1, *([1900] + [65535] * 17))
            data = trusted.encode(msg)
        elif kind == "nonfinite":
            data = trusted.encode(rng.choice(_nonfinite(rng, target_sysid)))
        elif kind == "extreme":
            data = stranger.encode(rng.choice(_extreme(rng, target_sysid)))
        elif kind == "mavlink1":
            data = bytes(tpl.pack(v1.mav, force_mavlink1=True))
        else:  # unknown_id: a well-formed MAVLink 2 frame of an id the dialect does not know
            payload = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 40)))
            msgid = rng.choice([9999, 12345, 60000, 0xFFFFFF])
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, rng.randrange(256),
                              stranger.mav.srcSystem, 77, msgid & 0xFFFF, msgid >> 16)
            crc = _x25(hdr[1:] + payload)
            data = hdr + payload + struct.pack("<H", crc)
        yield kind, data


def _x25(buf: bytes) -> int:
    crc = 0xFFFF
    for b in buf:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def send_hostile(
    host: str,
    port: int,
    n: int,
    *,
    rate_hz: float = 500.0,
    seed: int = 0,
    peer_sysid: int = 255,
    target_sysid: int = 1,
    flood_every: int = 1000,
    flood_size: int = 200,
    max_seconds: float = 120.0,
) -> Counter:
    """Send ``n`` hostile datagrams to ``host:port`` (loopback only); return counts by kind.

    Every ``flood_every`` datagrams a burst of ``flood_size`` is sent back to back (a flood at many
    times the normal rate). Bounded in count and in time (``max_seconds``). The counts also carry the
    oracle ``expected_rejected``: what a receiver framing each datagram with ``protocol.Codec`` must
    reject, computed here by doing exactly that.
    """
    if not ipaddress.ip_address(socket.gethostbyname(host)).is_loopback:
        raise ValueError(f"send_hostile targets loopback only, not {host}")
    sent: Counter = Counter()
    oracle = Codec(target_sysid, 1, datagram=True)
    t_end = time.monotonic() + max_seconds
    period = 1.0 / rate_hz
    next_t = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i, (kind, data) in enumerate(hostile_datagrams(n, seed=seed, peer_sysid=peer_sysid,
                                                           target_sysid=target_sysid)):
            if time.monotonic() > t_end:
                break
            burst = flood_every and i % flood_every == flood_every - 1
            for _j in range(1 + (flood_size if burst else 0)):
                try:
                    s.sendto(data, (host, port))
                    sent[kind if _j == 0 else "flood"] += 1
                    oracle.feed(data)
                except OSError:
                    sent["send_error"] += 1
            next_t += period
            sent["expected_rejected"] = oracle.counters.rejected
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return sent
