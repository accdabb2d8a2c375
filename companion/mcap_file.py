"""One MCAP file laid out as :mod:`protocol.recording` says: the one writer of flight recordings.

The companion's writer process (:mod:`companion._mcap_writer`) and ``tools tlog import`` both write
through :class:`RecordingFile`, so a flight and an imported tlog have the same topics, schemas,
encodings, publish times and redaction. It lives here, not in ``protocol``, because it does I/O and
needs mcap (``protocol`` does neither, and ``plantsim``, which imports ``protocol``, never records);
``tools`` may import ``companion``, the other way round is not allowed. The flight process itself
does not import it: only its writer process does.
"""

from __future__ import annotations

import json
import math
import operator
import struct
from collections.abc import Callable
from json.encoder import encode_basestring_ascii
from typing import Any, BinaryIO, Protocol

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from protocol import recording, topics
from protocol.codec import Codec, Frame
from protocol.schema import jsonable

__all__ = ["RecordingFile", "Tee", "FLIGHT_CHUNK_SIZE", "BULK_CHUNK_SIZE", "COMPRESSION"]

FLIGHT_CHUNK_SIZE = 64 * 1024
"""Uncompressed chunk size of a live recording [bytes]: small keeps each chunk close short (under 1 ms)
and bounds what a killed process loses."""
BULK_CHUNK_SIZE = 1024 * 1024
"""Chunk size for files written in one go (imports) [bytes]: fewer, better-compressed chunks."""
COMPRESSION = CompressionType.ZSTD


def _message_encoder(msg: Any) -> Callable[[Any], bytes]:
    """A function writing messages of ``msg``'s type as :func:`protocol.schema.encode_message_json`
    does, byte for byte, without building the dict: the keys are laid out once per type. A message
    whose fields are all plain ints and finite floats (almost every one) is one ``%`` format; any
    other value is written as ``json.dumps`` writes it, through the reference encoder where it is
    not a plain int, float or text."""
    head = '{"mavpackettype":' + encode_basestring_ascii(msg.get_type())
    names = list(msg.fieldnames)
    fields = [(',' + encode_basestring_ascii(f) + ':', f, t == "char")
              for f, t in zip(names, msg.fieldtypes, strict=False)]
    tail = ',"_header":{"srcSystem":%d,"srcComponent":%d,"seq":%d,"signed":%s}}'
    isfinite = math.isfinite
    get_all = operator.attrgetter(*names) if len(names) > 1 else (lambda m: (getattr(m, names[0]),))
    sample = get_all(msg) if names else ()
    sig = tuple(type(v) for v in sample)
    numeric = bool(names) and all(t in (int, float) for t in sig)
    template = head + "".join(key + ("%r" if t is float else "%d") for (key, _, _), t in zip(fields, sig, strict=True)) + tail
    float_at = [i for i, t in enumerate(sig) if t is float]

    def slow(m: Any) -> bytes:
        parts = [head]
        for key, fname, is_char in fields:
            v = getattr(m, fname)
            t = type(v)
            if t is float:
                parts += (key, float.__repr__(v) if isfinite(v) else "null")
            elif t is int:
                parts += (key, int.__repr__(v))
            elif t is bytes and is_char:
                parts += (key, encode_basestring_ascii(v.decode("utf-8", errors="replace")))
            elif t is str:
                parts += (key, encode_basestring_ascii(v))
            else:
                parts += (key, json.dumps(jsonable(v), separators=(",", ":"), allow_nan=False))
        parts.append(tail % (m.get_srcSystem(), m.get_srcComponent(), m.get_seq(),
                             "true" if getattr(m, "_signed", False) else "false"))
        return "".join(parts).encode()

    if not numeric:
        return slow

    def fast(m: Any) -> bytes:
        vals = get_all(m)
        # a sum of floats is finite only if each one is (an overflow just takes the slow path)
        if tuple(map(type, vals)) != sig or not isfinite(sum([vals[i] for i in float_at])):
            return slow(m)
        return (template % (*vals, m.get_srcSystem(), m.get_srcComponent(), m.get_seq(),
                            "true" if getattr(m, "_signed", False) else "false")).encode()

    return fast


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time


class _MessageIndex(MessageIndex):
    """mcap's message index record, written in one ``struct.pack`` (the same bytes as its own
    ``write``, which packs each of the chunk's entries apart)."""

    def write(self, stream: Any) -> None:
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(struct.pack(f"<HI{2 * n}Q", self.channel_id, n * 16, *[v for rec in self.records for v in rec]))
        stream.finish_record()


def _message_adder(writer: Writer) -> Callable[[int, int, bytes, int], None]:
    """``writer.add_message(channel_id, log_time, data, publish_time)`` as mcap's chunked writer does
    it, byte for byte, in a few lines instead of its chain of record builders (a third of what the
    recording's writer process spent per message); the public method where the writer does not have
    the layout this was written against (another mcap version, no chunks)."""
    public = writer.add_message

    def add_public(cid: int, log_time: int, data: bytes, publish_time: int) -> None:
        public(channel_id=cid, log_time=log_time, data=data, publish_time=publish_time)

    stats = getattr(writer, "_Writer__statistics", None)
    cb = getattr(writer, "_Writer__chunk_builder", None)
    chunk_size = getattr(writer, "_Writer__chunk_size", None)
    finalize = getattr(writer, "_Writer__finalize_chunk", None)
    rw: Any = getattr(cb, "record_writer", None)
    if (stats is None or cb is None or not isinstance(chunk_size, int) or finalize is None
            or not hasattr(rw, "_buffer") or not isinstance(getattr(cb, "message_indices", None), dict)
            or not all(hasattr(cb, a) for a in ("num_messages", "message_start_time", "message_end_time"))
            or not all(hasattr(stats, a) for a in ("message_count", "message_start_time", "message_end_time",
                                                    "channel_message_counts"))):
        return add_public
    pack = _MESSAGE_HEAD.pack
    opcode = int(Opcode.MESSAGE)
    indices = cb.message_indices
    counts = stats.channel_message_counts

    def add(cid: int, log_time: int, data: bytes, publish_time: int) -> None:
        # Writer.add_message: the file's statistics
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        counts[cid] += 1
        stats.message_count += 1
        # ChunkBuilder.add_message: the chunk's times and message index, then Message.write
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        buf = rw._buffer  # replaced by a new one each time the chunk is closed
        index = indices.get(cid)
        if index is None:
            index = indices[cid] = _MessageIndex(channel_id=cid, records=[])
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(pack(opcode, 22 + len(data), cid, 0, log_time, publish_time))
        buf.write(data)
        if buf.tell() > chunk_size:
            finalize()

    return add


_dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def _finite(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with its non-finite floats, and those of the dicts it holds, as None (what
    :func:`protocol.schema.jsonable` makes of them; a control record holds a NaN on every tick of a
    controller without augmentation); the record itself when it has none."""
    isfinite = math.isfinite
    out = None
    for k, v in record.items():
        t = type(v)
        if t is float:
            if isfinite(v):
                continue
            v = None
        elif t is dict:
            w = _finite(v)
            if w is v:
                continue
            v = w
        else:
            continue
        if out is None:
            out = dict(record)
        out[k] = v
    return record if out is None else out


_IFLAG_SIGNED = 0x01  # the one MAVLink 2 incompatibility flag a parser accepts


class Tee(Protocol):
    """A second consumer of what a recording holds (``companion.live.LiveServer``): told each channel
    as it is registered and given each message as it is written, the same bytes at the same log time."""

    def channel(self, topic: str, message_encoding: str, schema_name: str = "", schema_encoding: str = "",
                schema_data: bytes = b"") -> None: ...

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None: ...


class RecordingFile:
    """Write one recording to ``path`` (created, replacing any file there).

    Parameters
    ----------
    path
        The MCAP file.
    library
        The writer named in the file's header (``rollpilot-companion``, ``rollpilot-tools tlog import``).
    chunk_size
        Uncompressed chunk size [bytes].
    tee
        Also hand every channel and message to this consumer (the live view), as they are written.

    ``stats`` counts what was written (``written``, per topic in ``topics``), ``redacted`` frames
    and ``flushes``.
    """

    def __init__(self, path: str, *, library: str, chunk_size: int = FLIGHT_CHUNK_SIZE, tee: Tee | None = None) -> None:
        self.file: BinaryIO = open(path, "wb")
        self.writer = Writer(self.file, chunk_size=chunk_size, compression=COMPRESSION)
        self.writer.start(profile="", library=library)
        self._add_message = _message_adder(self.writer)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._schema_data: dict[str, bytes] = {}
        self._message_channels: dict[tuple[str, str], tuple[str, int]] = {}  # (direction, name) -> (topic, id)
        self._encoders: dict[str, Callable[[Any], bytes]] = {}
        self._json_channels: dict[str, int] = {}
        self.tee = tee
        self._decoder = Codec(0, 0, datagram=True)  # one frame per call: a datagram
        self.stats: dict[str, Any] = {"written": 0, "flushes": 0, "redacted": 0, "topics": {}}

    # -- registration ---------------------------------------------------------------------------
    def _schema_id(self, name: str, schema: dict[str, Any]) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            data = json.dumps(schema).encode()
            sid = self.writer.register_schema(name=name, encoding=topics.JSONSCHEMA_ENCODING, data=data)
            self._schemas[name] = sid
            self._schema_data[name] = data
        return sid

    def _channel(self, topic: str, schema: tuple[str, dict[str, Any]] | None, encoding: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema_id(*schema) if schema is not None else 0
            cid = self.writer.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
            self._channels[topic] = cid
            if self.tee is not None:
                if schema is None:
                    self.tee.channel(topic, encoding)
                else:
                    self.tee.channel(topic, encoding, schema[0], topics.JSONSCHEMA_ENCODING, self._schema_data[schema[0]])
        return cid

    def _add(self, topic: str, cid: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self._add_message(cid, log_time_ns, data, publish_time_ns)
        if self.tee is not None:
            self.tee.log(topic, data, log_time_ns)
        self.stats["written"] += 1
        t = self.stats["topics"]
        t[topic] = t.get(topic, 0) + 1

    # -- records --------------------------------------------------------------------------------
    def frame(self, direction: str, raw: bytes, log_time_ns: int) -> list[Frame] | None:
        """One frame as it was on the wire, ``direction`` ``"rx"`` or ``"tx"``.

        Its bytes go to the raw topic whatever they hold; each message decoded from them also goes
        as JSON to its message topic, both at the vehicle's publish time. Returns what decoding
        found (the caller records rejected parts as it knows best), or None when the redaction
        rule kept the frame out of the file.
        """
        if recording.never_recorded(raw):
            self.stats["redacted"] += 1
            return None
        frames = self._one_frame(raw)
        if frames is None:
            frames = self._decoder.feed(raw)
        msg = next((fr.msg for fr in frames if fr.msg is not None), None)
        pub = recording.publish_time_ns(msg, log_time_ns)
        rt = recording.raw_topic(direction)
        self._add(rt, self._channel(rt, None, topics.MAVLINK_ENCODING), raw, log_time_ns, pub)
        if msg is not None:
            name = msg.get_type()
            key = (direction, name)
            known = self._message_channels.get(key)
            if known is None:
                mt = recording.message_topic(direction, name)
                cid = self._channel(mt, recording.message_schema(name), topics.JSON_ENCODING)
                known = self._message_channels[key] = (mt, cid)
            enc = self._encoders.get(name)
            if enc is None:
                enc = self._encoders[name] = _message_encoder(msg)
            self._add(known[0], known[1], enc(msg), log_time_ns, pub)
        return frames

    def _one_frame(self, raw: bytes) -> list[Frame] | None:
        """``raw`` decoded directly when it is exactly one well-formed frame (what a flight records:
        one frame per record), as the parser would decode it, without its byte-by-byte framing;
        None for anything else (the parser then says what it is)."""
        if len(raw) < 8 or raw[0] not in (0xFD, 0xFE) or (raw[0] == 0xFD and raw[2] & ~_IFLAG_SIGNED):
            return None
        try:
            msg = self._decoder.mav.decode(bytearray(raw))
        except Exception:  # bad CRC, length, payload: the parser's path reports it
            return None
        if msg.get_type().startswith("UNKNOWN_") or msg.get_type() == "BAD_DATA":
            return None
        return [Frame(raw, msg)]

    def rejected(self, reason: str, raw: bytes, log_time_ns: int) -> None:
        """Input that was not a valid frame: its reason, length and (unless redacted) first bytes."""
        cid = self._channel(topics.REJECTED_RX, recording.json_topic_schema(topics.REJECTED_RX), topics.JSON_ENCODING)
        self._add(topics.REJECTED_RX, cid, recording.json_body(recording.rejected_record(reason, raw)),
                  log_time_ns, log_time_ns)

    def json_record(self, topic: str, record: dict[str, Any], log_time_ns: int, publish_time_ns: int = 0) -> None:
        """A JSON record (a control tick, an event) on ``topic``; publish time 0 means the log time."""
        cid = self._json_channels.get(topic)
        if cid is None:
            cid = self._json_channels[topic] = self._channel(topic, recording.json_topic_schema(topic),
                                                              topics.JSON_ENCODING)
        try:  # plain values (most ticks): json.dumps writes them as recording.json_body does
            body = _dumps(_finite(record)).encode()
        except (ValueError, TypeError):  # a NaN deeper down, a numpy scalar, bytes: the reference's conversions
            body = recording.json_body(record)
        self._add(topic, cid, body, log_time_ns, publish_time_ns or log_time_ns)

    def metadata(self, name: str, data: dict[Any, Any]) -> None:
        self.writer.add_metadata(name, recording.metadata_record(data))

    # -- file -----------------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the current chunk and write it out."""
        self.writer.flush()
        self.stats["flushes"] += 1

    def finish(self) -> None:
        """Write the summary and index, close the file."""
        try:
            self.writer.finish()
        finally:
            self.file.close()

    def __enter__(self) -> RecordingFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()
