"""Sans-I/O MAVLink 2 framing over pymavlink: bytes in, frames out; messages in, bytes out.

pymavlink does the framing, CRC and signing. What it does not do, and this module adds, is the
datagram discipline hostile input needs: a UDP datagram is parsed whole and any partial frame left at
its end is dropped, because a truncated junk frame otherwise leaves the stream parser out of step
(a later 0xFD byte inside a valid payload then keeps it there). Stream links (TCP, serial) keep the
remainder for the next read. Everything rejected is counted and returned, never raised.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import attrgetter, itemgetter
from typing import Any

from protocol.mavlink import MAVLinkMessage, dialect

__all__ = ["Codec", "CodecCounters", "Frame", "frame_crc"]

_IDLE_EXPECTED_LENGTH = dialect.HEADER_LEN_V1 + 2  # what pymavlink's parser starts from
_IDLE_EXPECTED_LENGTH_V2 = dialect.HEADER_LEN_V2 + 2  # what it is left at after a MAVLink 2 frame
_V2_FRAME_MIN = dialect.HEADER_LEN_V2 + 2  # header and CRC: a frame of an empty payload
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink_header.pack's MAVLink 2 layout


def _crc_slow(data: bytes | bytearray, value: int) -> int:
    """pymavlink's pure-Python CRC, where fastcrc is not installed."""
    c = dialect.x25crc()
    c.crc = value
    c.accumulate(data)
    return int(c.crc)


# frame_crc(data, value): the MAVLink frame checksum (CRC-16/MCRF4XX) of ``data`` from a running
# ``value``, as pymavlink's decode computes it (with fastcrc's, where installed, as pymavlink does)
# but without its object per frame; the recording's writer checks its frames with it too
frame_crc: Callable[[bytes | bytearray, int], int] = _crc_slow
try:
    from fastcrc.crc16 import mcrf4xx as _crc_fast

    frame_crc = _crc_fast
except ImportError:  # pragma: no cover - fastcrc is a dependency
    pass


class _Layout:
    """What the fast paths need of one numeric message type (no arrays, no strings): its class,
    struct, CRC extra, and the two field orders (the wire's, sorted by size; the class's)."""

    __slots__ = ("cls", "unpacker", "size", "crc_extra", "to_fields", "from_fields", "msg_id")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.unpacker: struct.Struct = cls.unpacker
        self.size = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        self.msg_id = cls.id
        orders = list(cls.orders)
        n = len(orders)
        # wire tuple -> constructor arguments (decode); message -> wire values (pack)
        wire = list(cls.ordered_fieldnames)
        self.to_fields: Callable[[tuple[Any, ...]], Any]
        self.from_fields: Callable[[Any], Any]
        if n > 1:
            self.to_fields, self.from_fields = itemgetter(*orders), attrgetter(*wire)
        else:  # a getter of one item returns it bare, not in a tuple
            one, name = orders[0], wire[0]

            def to_fields(t: tuple[Any, ...]) -> tuple[Any]:
                return (t[one],)

            def from_fields(m: Any) -> tuple[Any]:
                return (getattr(m, name),)

            self.to_fields, self.from_fields = to_fields, from_fields

    @staticmethod
    def of(cls: Any) -> _Layout | None:
        """The layout of ``cls``, or None where the fast paths do not apply (arrays, strings, no fields)."""
        if cls is None or not cls.orders or any(n != 1 for n in cls.lengths) \
                or any("char" in t for t in cls.fieldtypes) or len(cls.orders) != len(cls.ordered_fieldnames):
            return None
        return _Layout(cls)


_LAYOUTS: dict[int, _Layout | None] = {}


def _layout(msg_id: int) -> _Layout | None:
    try:
        return _LAYOUTS[msg_id]
    except KeyError:
        lay = _LAYOUTS[msg_id] = _Layout.of(dialect.mavlink_map.get(msg_id))
        return lay


# the fast paths hold only for what they were written against: MAVLink 2 on the wire, CRCs checked
_FAST = float(dialect.WIRE_PROTOCOL_VERSION) == 2.0 and not getattr(dialect, "MAVLINK_IGNORE_CRC", 0)


@dataclass(frozen=True)
class Frame:
    """One thing the parser produced: a decoded message, or a rejected chunk with the reason."""

    raw: bytes
    msg: MAVLinkMessage | None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def name(self) -> str:
        return self.msg.get_type() if self.msg is not None else "BAD_DATA"


@dataclass
class CodecCounters:
    """Running counts of what came in, by kind."""

    frames_ok: int = 0
    bad_data: int = 0  # junk bytes, bad CRC, bad signature: anything pymavlink refused
    bad_crc: int = 0
    bad_signature: int = 0  # signed, but the signature is wrong (wrong key, tampered)
    unsigned_rejected: int = 0  # signing required and the frame was not signed
    replay_rejected: int = 0  # correctly signed, but its timestamp is not newer (a replay)
    unknown_id: int = 0  # a well-formed frame of a message this dialect does not know
    mavlink1: int = 0  # well-formed MAVLink 1 frames (accepted, but counted)
    partial_dropped: int = 0  # datagrams that ended in the middle of a frame
    bytes_in: int = 0
    frames_out: int = 0
    bytes_out: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)

    @property
    def rejected(self) -> int:
        return self.bad_data + self.unknown_id + self.partial_dropped

    def as_dict(self) -> dict[str, int]:
        d = {k: v for k, v in vars(self).items() if k != "by_reason"}
        d["rejected"] = self.rejected
        return d


def _reason_key(reason: str) -> str:
    r = reason.lower()
    if "crc" in r:
        return "bad_crc"
    if "signature" in r or "signed" in r:
        return "bad_signature"
    if "prefix" in r:
        return "bad_prefix"
    return "other"


class Codec:
    """Frame and unframe MAVLink 2 for one link, as system/component ``source_system/source_component``.

    Parameters
    ----------
    source_system, source_component
        Our ids, stamped on every frame we encode.
    datagram
        True for packet links (UDP): each ``feed`` is one whole datagram and a partial frame at its end
        is dropped. False for byte streams (TCP, serial).
    """

    def __init__(self, source_system: int, source_component: int, *, datagram: bool = True) -> None:
        self.mav = dialect.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.datagram = datagram
        self.counters = CodecCounters()

    # -- receive ---------------------------------------------------------------------------------
    def feed(self, data: bytes) -> list[Frame]:
        """Parse ``data`` and return every frame found, good or rejected, in order."""
        self.counters.bytes_in += len(data)
        if self.datagram and self._whole_v2_frame(data):
            return self._feed_frame(data)
        out: list[Frame] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink can still raise on some malformed input
            self._reset_parser()
            self._count_bad(str(exc))
            return [Frame(bytes(data), None, f"parser error: {exc}")]
        for m in msgs:
            out.append(self._classify(m))
        if self.datagram and self.mav.buf_len() > 0:
            tail = bytes(self.mav.buf[self.mav.buf_index :])
            self._reset_parser()
            self.counters.partial_dropped += 1
            self.counters.by_reason["partial"] = self.counters.by_reason.get("partial", 0) + 1
            out.append(Frame(tail, None, "partial frame at end of datagram"))
        return out

    def _whole_v2_frame(self, data: bytes) -> bool:
        """Whether ``data`` is exactly one MAVLink 2 frame by its header (length, signed flag), the
        parser idle: what nearly every datagram is."""
        mav = self.mav
        return (len(data) >= _V2_FRAME_MIN and data[0] == dialect.PROTOCOL_MARKER_V2
                and not data[2] & ~dialect.MAVLINK_IFLAG_SIGNED
                and len(data) == data[1] + _V2_FRAME_MIN + (dialect.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] else 0)
                and mav.buf_index == len(mav.buf) and mav.callback is None)

    def _feed_frame(self, data: bytes) -> list[Frame]:
        """:meth:`feed` of one whole frame: pymavlink's ``decode`` of it, with what its byte-wise
        framing (``parse_buffer``) would have done around the decode (its counts and state, a
        MAVError made a bad-data message), without that framing's two passes per frame."""
        mav = self.mav
        mav.total_bytes_received += len(data)
        mav.have_prefix_error = False
        mav.expected_length = _IDLE_EXPECTED_LENGTH_V2
        mbuf = bytearray(data)
        if _FAST and not data[2] and mav.signing.secret_key is None:
            m = self._decode_fast(mbuf)
            if m is not None:  # a good frame of a known type: what _classify would make of it
                mav.total_packets_received += 1
                self.counters.frames_ok += 1
                return [Frame(data if type(data) is bytes else bytes(data), m)]
        try:
            m = mav.decode(mbuf)
        except dialect.MAVError as reason:
            m = dialect.MAVLink_bad_data(mbuf, reason.message)
            mav.total_receive_errors += 1
        except Exception as exc:  # as parse_buffer would have raised it
            self._reset_parser()
            self._count_bad(str(exc))
            return [Frame(bytes(data), None, f"parser error: {exc}")]
        mav.total_packets_received += 1
        return [self._classify(m)]

    @staticmethod
    def _decode_fast(msgbuf: bytearray) -> MAVLinkMessage | None:
        """pymavlink's ``decode`` of one unsigned MAVLink 2 frame of a numeric message type, the
        same message object (fields, header, CRC, buffers), with a struct and one C call where it
        loops over the fields and bytes in Python; None for anything else, a bad CRC included (its
        ``decode`` then says what is wrong, as it always did).

        Written by hand because pymavlink's decode was the largest single cost of a lockstep tick
        in both flight processes; the tests check it against pymavlink's for every such type.
        """
        n = len(msgbuf)
        msg_id = msgbuf[7] | msgbuf[8] << 8 | msgbuf[9] << 16
        lay = _LAYOUTS[msg_id] if msg_id in _LAYOUTS else _layout(msg_id)
        if lay is None:
            return None
        crc = msgbuf[n - 2] | msgbuf[n - 1] << 8
        if crc != frame_crc(lay.crc_extra, frame_crc(msgbuf[1 : n - 2], 0xFFFF)):
            return None
        payload = msgbuf[10 : n - 2]
        size = lay.size
        if len(payload) < size:
            payload.extend(bytes(size - len(payload)))  # MAVLink 2 trims a payload's trailing zeros
        m = lay.cls(*lay.to_fields(lay.unpacker.unpack_from(payload)))
        m._signed = False
        m._msgbuf = msgbuf
        m._payload = msgbuf[6 : n - 2]
        m._crc = crc
        m._header = dialect.MAVLink_header(msg_id, 0, msgbuf[3], msgbuf[1], msgbuf[4], msgbuf[5], msgbuf[6])
        return m

    def _classify(self, m: MAVLinkMessage) -> Frame:
        raw = bytes(m.get_msgbuf()) if m.get_msgbuf() is not None else b""
        name = m.get_type()
        if name == "BAD_DATA":
            reason = getattr(m, "reason", "bad data")
            data = bytes(getattr(m, "data", raw))
            if reason == "Invalid signature":
                reason = self._signature_reason(data)
            self._count_bad(reason)
            return Frame(data, None, reason)
        if name.startswith("UNKNOWN_"):
            self.counters.unknown_id += 1
            self.counters.by_reason["unknown_id"] = self.counters.by_reason.get("unknown_id", 0) + 1
            return Frame(raw, m, f"unknown message id {m.get_msgId()}")
        self.counters.frames_ok += 1
        if raw[:1] == b"\xfe":
            self.counters.mavlink1 += 1
        return Frame(raw, m)

    def _signature_reason(self, data: bytes) -> str:
        """Why pymavlink refused a frame's signature: unsigned, replayed, or wrong."""
        key = self.mav.signing.secret_key
        if len(data) < 12 or data[0] != 0xFD or not (data[2] & dialect.MAVLINK_IFLAG_SIGNED):
            return "unsigned frame (signing required)"
        if key is not None and len(data) >= 13 + 12:
            if hashlib.sha256(key + data[:-6]).digest()[:6] == data[-6:]:
                return "replayed signature timestamp"
        return "bad signature"

    def _count_bad(self, reason: str) -> None:
        self.counters.bad_data += 1
        key = _reason_key(reason)
        if key == "bad_crc":
            self.counters.bad_crc += 1
        elif reason.startswith("unsigned"):
            self.counters.unsigned_rejected += 1
            key = "unsigned"
        elif reason.startswith("replayed"):
            self.counters.replay_rejected += 1
            key = "replay"
        elif key == "bad_signature":
            self.counters.bad_signature += 1
        self.counters.by_reason[key] = self.counters.by_reason.get(key, 0) + 1

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = _IDLE_EXPECTED_LENGTH
        self.mav.have_prefix_error = False

    # -- signing -------------------------------------------------------------------------------
    def setup_signing(
        self,
        key: bytes,
        *,
        link_id: int,
        timestamp: int,
        sign_outgoing: bool = True,
        allow_unsigned: bool = False,
    ) -> None:
        """Sign what we send and check what we receive (pymavlink does both).

        ``timestamp`` is the signing clock [10 us since 2015-01-01]; the caller (the link, which owns
        the clock) advances it with :meth:`advance_signing_clock`. With ``allow_unsigned`` False,
        unsigned and badly signed frames are rejected and counted, as ArduPilot does.
        """
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        s = self.mav.signing
        s.secret_key = bytes(key)
        s.sign_outgoing = sign_outgoing
        s.link_id = link_id & 0xFF
        s.timestamp = int(timestamp)
        s.allow_unsigned_callback = (lambda _mav, _msg_id: True) if allow_unsigned else None
        self.mav.check_signature = self._check_signature  # see _check_signature

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's check with the order fixed: signature first, then the replay window.

        pymavlink records a stream's timestamp before comparing the signature, so one forged frame
        with a far-future timestamp would make every later genuine frame of that stream look like a
        replay. ArduPilot checks the signature first; so do we.
        """
        s = self.mav.signing
        if s.secret_key is None or len(msgbuf) < 13:
            return False
        if hashlib.sha256(s.secret_key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav.mav_sign_unpacker.unpack(bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream_key = (msgbuf[-13], src_system, src_component)
        last = s.stream_timestamps.get(stream_key)
        if last is not None and timestamp <= last:
            return False
        if last is None and timestamp + 6000 * 1000 < s.timestamp:  # a new stream over a minute old
            return False
        s.stream_timestamps[stream_key] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        return True

    def advance_signing_clock(self, timestamp: int) -> None:
        """Move the signing clock forward to ``timestamp`` (never back)."""
        s = self.mav.signing
        if s.secret_key is not None and timestamp > s.timestamp:
            s.timestamp = int(timestamp)

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    # -- send ------------------------------------------------------------------------------------
    def encode(self, msg: MAVLinkMessage) -> bytes:
        """Pack ``msg`` with our ids and the next sequence number (signed if signing is set up)."""
        lay = _layout(msg._header.msgId) if _FAST and not self.mav.signing.sign_outgoing else None
        buf = self._pack_fast(msg, lay) if lay is not None and type(msg) is lay.cls else msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        self.mav.total_bytes_sent += len(buf)
        self.counters.frames_out += 1
        self.counters.bytes_out += len(buf)
        return bytes(buf)

    def _pack_fast(self, msg: MAVLinkMessage, lay: _Layout) -> bytes:
        """``msg.pack(mav)`` of an unsigned MAVLink 2 frame of a numeric message type, the same bytes
        and the same state left on ``msg``, without pymavlink's loop over the payload's trailing
        zeros and its two CRC objects (a third of a tick's framing; the tests compare the two)."""
        mav = self.mav
        payload = lay.unpacker.pack(*lay.from_fields(msg))
        body = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 trims trailing zeros, keeps one byte
        mid = lay.msg_id
        head = _V2_HEADER.pack(253, len(body), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, mid & 0xFFFF, mid >> 16)
        crc = frame_crc(lay.crc_extra, frame_crc(head[1:] + body, 0xFFFF))
        out = head + body + bytes((crc & 0xFF, crc >> 8))
        msg._payload = body
        msg._header = dialect.MAVLink_header(mid, 0, 0, len(body), mav.seq, mav.srcSystem, mav.srcComponent)
        msg._msgbuf = bytearray(out)
        msg._crc = crc
        return out

    @property
    def seq(self) -> int:
        seq: int = self.mav.seq
        return seq
