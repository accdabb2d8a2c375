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
from protocol.codec import Codec, Frame, frame_crc
from protocol.mavlink import dialect
from protocol.schema import jsonable

__all__ = ["RecordingFile", "Tee", "FLIGHT_CHUNK_SIZE", "BULK_CHUNK_SIZE", "COMPRESSION"]

FLIGHT_CHUNK_SIZE = 64 * 1024
"""Uncompressed chunk size of a live recording [bytes]: small keeps each chunk close short (under 1 ms)
and bounds what a killed process loses."""
BULK_CHUNK_SIZE = 1024 * 1024
"""Chunk size for files written in one go (imports) [bytes]: fewer, better-compressed chunks."""
COMPRESSION = CompressionType.ZSTD


def _numeric_template(name: str, names: list[str], sig: tuple[type, ...]) -> str:
    """The ``%`` format of a message of plain ints and finite floats ``sig`` (in ``names``' order),
    then its header's source system, component, sequence and signed flag, as
    :func:`protocol.schema.encode_message_json` writes it."""
    head = '{"mavpackettype":' + encode_basestring_ascii(name)
    return (head + "".join(',' + encode_basestring_ascii(f) + ':' + ("%r" if t is float else "%d")
                           for f, t in zip(names, sig, strict=True)) + _HEADER_TAIL)


_HEADER_TAIL = ',"_header":{"srcSystem":%d,"srcComponent":%d,"seq":%d,"signed":%s}}'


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
    tail = _HEADER_TAIL
    isfinite = math.isfinite
    get_all = operator.attrgetter(*names) if len(names) > 1 else (lambda m: (getattr(m, names[0]),))
    sample = get_all(msg) if names else ()
    sig = tuple(type(v) for v in sample)
    numeric = bool(names) and all(t in (int, float) for t in sig)
    template = _numeric_template(msg.get_type(), names, sig) if numeric else ""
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


class _Layout:
    """How :meth:`RecordingFile.frame_fast` decodes and writes one message type: its payload's struct,
    the order of its fields, its CRC extra, its ``%`` format, and where its timestamp is."""

    __slots__ = ("name", "unpack", "size", "order", "crc_extra", "template", "float_at", "time_at", "time_scale",
                 "channels")

    def __init__(self, cls: Any) -> None:
        self.name: str = cls.msgname
        self.unpack = cls.unpacker.unpack
        self.size: int = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        names = list(cls.fieldnames)
        self.order = operator.itemgetter(*cls.orders)
        codes = [c for c in cls.unpacker.format if c.isalpha()]  # one code per field: the layout has no arrays
        sig = tuple(float if codes[i] in "fd" else int for i in cls.orders)
        self.template = _numeric_template(self.name, names, sig)
        self.float_at = [i for i, t in enumerate(sig) if t is float]
        # protocol.recording.vehicle_time_ns: time_boot_ms where the message has it, else time_usec
        self.time_at, self.time_scale = next(((names.index(f), k) for f, k in (("time_boot_ms", 1_000_000),
                                                                               ("time_usec", 1_000)) if f in names),
                                             (-1, 0))
        self.channels: dict[str, tuple[str, int]] = {}  # direction -> (topic, channel id)

    @staticmethod
    def of(cls: Any) -> _Layout | None:
        """The layout of ``cls``, or None where the fast path does not apply: arrays or text
        (pymavlink's decode regroups and trims them), or a type never recorded."""
        if (cls is None or cls.id in recording.NEVER_RECORDED_IDS or any(n != 1 for n in cls.lengths)
                or any(t == "char" for t in cls.fieldtypes) or len(cls.orders) != len(cls.fieldnames)
                or len([c for c in cls.unpacker.format if c.isalpha()]) != len(cls.fieldnames)
                or len(cls.fieldnames) < 2):
            return None
        return _Layout(cls)


_isfinite = math.isfinite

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
        self._layouts: dict[int, _Layout | None] = {}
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

    def frame_fast(self, direction: str, raw: bytes, log_time_ns: int) -> bool:
        """:meth:`frame` for a frame that is one unsigned MAVLink 2 message of a type with numeric
        fields only (what a flight records nearly always), decoded with its type's struct instead
        of through a pymavlink message object: the same records, byte for byte (the tests check it
        against :meth:`frame`). It checks the length and the CRC as pymavlink's decode does.
        False, having written nothing, for anything else: the caller then calls :meth:`frame`.

        Written by hand because the decode and its message object were a third of the recording
        writer's CPU per frame; the JSON and the times are those :meth:`frame` writes.
        """
        n = len(raw)
        if n < 12 or raw[0] != 0xFD or raw[2] != 0 or raw[1] != n - 12:
            return False
        msgid = raw[7] | raw[8] << 8 | raw[9] << 16
        if msgid in self._layouts:
            lay = self._layouts[msgid]
        else:
            lay = self._layouts[msgid] = _Layout.of(dialect.mavlink_map.get(msgid))
        if lay is None or (raw[n - 2] | raw[n - 1] << 8) != frame_crc(lay.crc_extra, frame_crc(raw[1 : n - 2], 0xFFFF)):
            return False
        payload = raw[10 : n - 2]
        if len(payload) < lay.size:
            payload += bytes(lay.size - len(payload))  # MAVLink 2 trims a payload's trailing zeros
        vals = lay.order(lay.unpack(payload[: lay.size]))
        if not _isfinite(sum([vals[i] for i in lay.float_at])):
            return False  # a NaN or an infinity: the message object's encoder writes it as null
        t = vals[lay.time_at] * lay.time_scale if lay.time_at >= 0 else 0
        pub = t or log_time_ns
        rt = recording.raw_topic(direction)
        self._add(rt, self._channel(rt, None, topics.MAVLINK_ENCODING), raw, log_time_ns, pub)
        known = lay.channels.get(direction)
        if known is None:  # registered after the raw topic's channel, as frame() does
            mt = recording.message_topic(direction, lay.name)
            known = lay.channels[direction] = (mt, self._channel(mt, recording.message_schema(lay.name),
                                                                 topics.JSON_ENCODING))
        # the writer's parser holds no signing key, so a message it decodes is never marked signed
        body = (lay.template % (*vals, raw[5], raw[6], raw[4], "false")).encode()
        self._add(known[0], known[1], body, log_time_ns, pub)
        return True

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
            body = _dumps(record).encode()  # finite already (the encoder refuses a NaN): no walk over it
        except (ValueError, TypeError):
            try:  # its NaNs and infinities as null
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
