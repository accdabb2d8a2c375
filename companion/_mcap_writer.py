"""The recorder's writer process: reads records from a pipe on stdin and writes the MCAP file.

Running apart from the control loop's process means its JSON encoding, chunk compression and disk
writes never hold the loop's GIL (a writer thread in the same process made the loop's p99 tick
latency several milliseconds). Its protocol on stdin: records of ``<I length><B kind><payload>``.
It ignores SIGINT, SIGTERM and SIGHUP (Ctrl-C, systemd or ``timeout`` signal the whole process
group): the parent finishes it by closing the pipe, and if the parent dies the end of the pipe
finishes the file just the same.
"""

from __future__ import annotations

import json
import marshal
import os
import resource
import select
import signal
import struct
import sys
import time
from typing import Any

from mcap.writer import CompressionType, Writer

from protocol import topics
from protocol.codec import Codec
from protocol.mavlink import MAVLinkMessage
from protocol.schema import json_schema_for, jsonable, message_to_json_dict

__all__ = ["KIND_RX", "KIND_REJECTED", "KIND_TX", "KIND_JSON", "KIND_META", "KIND_FLUSH", "HEADER", "main"]

HEADER = struct.Struct("<IB")
STAMP = struct.Struct("<qq")  # log_time_ns, publish_time_ns (0: none)
KIND_RX, KIND_REJECTED, KIND_TX, KIND_JSON, KIND_META, KIND_FLUSH = range(1, 7)
NEVER_RECORDED = frozenset({"SETUP_SIGNING"})  # carries a signing key: never written

CONTROL_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "companion.control",
    "description": "One controller tick: what the loop saw, computed and sent",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "description": "tick number since start"},
        "t_s": {"type": "number", "description": "loop time since engage [s] (vehicle time in lockstep)"},
        "mode": {"type": "string", "description": "engagement mode"},
        "reference_rad": {"type": ["number", "null"]},
        "roll_rad": {"type": ["number", "null"], "description": "true roll angle from ATTITUDE [rad]"},
        "augmented_rad": {"type": ["number", "null"], "description": "roll + compensator augmentation [rad]; null when the controller has none"},
        "error_rad": {"type": ["number", "null"], "description": "reference - true roll [rad]"},
        "terms": {"type": "object", "additionalProperties": {"type": ["number", "null"]}},
        "aileron_rad": {"type": ["number", "null"], "description": "commanded aileron after limits [rad]"},
        "aileron_deg": {"type": ["number", "null"]},
        "aileron_unsat_rad": {"type": ["number", "null"]},
        "aileron_pwm": {"type": "integer", "description": "PWM sent on the roll channel [us]"},
        "saturated": {"type": "boolean"},
        "attitude_time_boot_ms": {"type": ["integer", "null"]},
        "stepped": {"type": "boolean", "description": "false when the last command was repeated without a controller step"},
        "stale_ticks": {"type": "integer"},
        "period_error_ns": {"type": ["integer", "null"], "description": "tick start - its deadline [ns]"},
        "latency_ns": {"type": ["integer", "null"], "description": "ATTITUDE receipt to override send [ns]"},
        "missed_deadlines": {"type": "integer", "description": "deadlines skipped so far"},
    },
    "required": ["tick", "t_s", "mode", "aileron_pwm", "stepped"],
}

EVENT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "companion.event",
    "type": "object",
    "properties": {"kind": {"type": "string"}, "text": {"type": "string"}, "data": {"type": "object"}},
    "required": ["kind", "text"],
}

REJECTED_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "mavlink.rejected",
    "type": "object",
    "properties": {"reason": {"type": "string"}, "length": {"type": "integer"}, "data_hex": {"type": "string"}},
    "required": ["reason", "length", "data_hex"],
}

JSON_TOPICS = {
    topics.CONTROL: ("companion.control", CONTROL_SCHEMA),
    topics.EVENTS: ("companion.event", EVENT_SCHEMA),
}


def vehicle_time_ns(msg: MAVLinkMessage) -> int | None:
    """The sender's own timestamp of ``msg`` [ns] (time_boot_ms or time_usec), when it has one."""
    t = getattr(msg, "time_boot_ms", None)
    if isinstance(t, int):
        return t * 1_000_000
    t = getattr(msg, "time_usec", None)
    if isinstance(t, int):
        return t * 1_000
    return None


class _FileWriter:
    def __init__(self, path: str, chunk_size: int) -> None:
        self.file = open(path, "wb")
        self.writer = Writer(self.file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="rollpilot-companion")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.decoder = Codec(0, 0, datagram=True)  # frames arrive one per record, already checked
        self.stats: dict[str, Any] = {"written": 0, "flushes": 0, "encode_errors": 0, "redacted": 0,
                                      "write_ns_max": 0, "error": None, "topics": {}}

    def _schema_id(self, name: str, schema: dict[str, Any]) -> int:
        sid = self.schemas.get(name)
        if sid is None:
            sid = self.writer.register_schema(name=name, encoding=topics.JSONSCHEMA_ENCODING,
                                              data=json.dumps(schema).encode())
            self.schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema_name: str | None, schema: dict[str, Any] | None, encoding: str) -> int:
        cid = self.channels.get(topic)
        if cid is None:
            sid = self._schema_id(schema_name, schema) if schema_name and schema is not None else 0
            cid = self.writer.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
            self.channels[topic] = cid
        return cid

    def _add(self, topic: str, cid: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self.writer.add_message(channel_id=cid, log_time=log_time_ns, data=data, publish_time=publish_time_ns)
        self.stats["written"] += 1
        t = self.stats["topics"]
        t[topic] = t.get(topic, 0) + 1

    def frame(self, prefix: str, raw_topic: str, raw: bytes, log_time_ns: int) -> None:
        frames = self.decoder.feed(raw)
        msg = frames[0].msg if frames else None
        if msg is None:
            self.rejected("undecodable frame", raw, log_time_ns)
            return
        name = msg.get_type()
        if name in NEVER_RECORDED:
            self.stats["redacted"] += 1
            return
        pub = vehicle_time_ns(msg) or log_time_ns
        self._add(raw_topic, self._channel(raw_topic, None, None, topics.MAVLINK_ENCODING), raw, log_time_ns, pub)
        try:
            schema = json_schema_for(name)
        except (AttributeError, KeyError):  # UNKNOWN_<id>: no definition
            schema = {"type": "object", "title": f"mavlink.{name}"}
        cid = self._channel(prefix + name, f"mavlink.{name}", schema, topics.JSON_ENCODING)
        body = json.dumps(message_to_json_dict(msg), separators=(",", ":"), allow_nan=False).encode()
        self._add(prefix + name, cid, body, log_time_ns, pub)

    def rejected(self, reason: str, raw: bytes, log_time_ns: int) -> None:
        rec = {"reason": reason, "length": len(raw), "data_hex": raw[:512].hex()}
        cid = self._channel(topics.REJECTED_RX, "mavlink.rejected", REJECTED_SCHEMA, topics.JSON_ENCODING)
        self._add(topics.REJECTED_RX, cid, json.dumps(rec).encode(), log_time_ns, log_time_ns)

    def json_record(self, topic: str, rec: dict[str, Any], log_time_ns: int, publish_time_ns: int) -> None:
        schema_name, schema = JSON_TOPICS.get(topic, (topic, {"type": "object"}))
        cid = self._channel(topic, schema_name, schema, topics.JSON_ENCODING)
        body = json.dumps(jsonable(rec), separators=(",", ":"), allow_nan=False).encode()
        self._add(topic, cid, body, log_time_ns, publish_time_ns or log_time_ns)

    def handle(self, kind: int, payload: bytes) -> None:
        if kind in (KIND_RX, KIND_TX):
            lt, _ = STAMP.unpack_from(payload)
            raw = payload[STAMP.size:]
            if kind == KIND_RX:
                self.frame(topics.RX_PREFIX, topics.RAW_RX, raw, lt)
            else:
                self.frame(topics.TX_PREFIX, topics.RAW_TX, raw, lt)
        elif kind == KIND_REJECTED:
            lt, _ = STAMP.unpack_from(payload)
            reason, raw = marshal.loads(payload[STAMP.size:])
            self.rejected(reason, raw, lt)
        elif kind == KIND_JSON:
            lt, pt = STAMP.unpack_from(payload)
            topic, rec = marshal.loads(payload[STAMP.size:])
            self.json_record(topic, rec, lt, pt)
        elif kind == KIND_META:
            name, data = marshal.loads(payload)
            self.writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        elif kind == KIND_FLUSH:
            self.flush()

    def flush(self) -> None:
        self.writer.flush()
        self.stats["flushes"] += 1

    def finish(self) -> None:
        self.writer.finish()
        self.file.close()


def _read_exact(fd: int, n: int, buf: bytearray) -> bool:
    while len(buf) < n:
        chunk = os.read(fd, max(65536, n - len(buf)))
        if not chunk:
            return False
        buf += chunk
    return True


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    path, chunk_size, flush_interval_s = argv[0], int(argv[1]), float(argv[2])
    max_bytes = int(argv[3]) if len(argv) > 3 else 0
    # Ctrl-C in a terminal, and a service manager's or `timeout`'s SIGTERM, reach the whole process
    # group: the writer outlives them and finishes the file when the companion closes the pipe (or
    # dies, which closes it too), so a stop never leaves it without its index
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    try:
        os.nice(10)  # below the control loop: woken by its writes, it must not preempt it
    except OSError:
        pass
    if max_bytes > 0:
        # a size cap (an SD card's worth, say): past it writes fail with EFBIG, handled like a full disk
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
    out = sys.stdout
    try:
        fw = _FileWriter(path, chunk_size)
    except OSError as exc:
        out.write(json.dumps({"ready": False, "error": f"{exc.strerror or exc}"}) + "\n")
        out.flush()
        return 1
    out.write(json.dumps({"ready": True}) + "\n")
    out.flush()
    fd = sys.stdin.fileno()
    buf = bytearray()
    failed = False
    last_flush = time.monotonic()
    eof = False
    while not eof:
        r, _, _ = select.select([fd], [], [], flush_interval_s / 2)
        if r:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                eof = True
            else:
                buf += chunk
        pos = 0
        while len(buf) - pos >= HEADER.size:
            n, kind = HEADER.unpack_from(buf, pos)
            if len(buf) - pos - HEADER.size < n:
                break
            payload = bytes(buf[pos + HEADER.size : pos + HEADER.size + n])
            pos += HEADER.size + n
            if failed:
                continue  # keep draining so the loop never blocks on a full pipe
            t0 = time.perf_counter_ns()
            try:
                fw.handle(kind, payload)
            except OSError as exc:
                failed = True
                fw.stats["error"] = f"{type(exc).__name__}: {exc}"
                sys.stderr.write(f"companion: recording failed: {fw.stats['error']}; flying on, file readable up to here\n")
            except (ValueError, TypeError, struct.error, EOFError):
                fw.stats["encode_errors"] += 1
            dt = time.perf_counter_ns() - t0
            if dt > fw.stats["write_ns_max"]:
                fw.stats["write_ns_max"] = dt
        del buf[:pos]
        now = time.monotonic()
        if not failed and now - last_flush >= flush_interval_s:
            last_flush = now
            try:
                fw.flush()
            except OSError as exc:
                failed = True
                fw.stats["error"] = f"{type(exc).__name__}: {exc}"
                sys.stderr.write(f"companion: recording failed: {fw.stats['error']}\n")
    if not failed:
        try:
            fw.finish()
        except OSError as exc:
            fw.stats["error"] = f"{type(exc).__name__}: {exc}"
    try:
        out.write(json.dumps(fw.stats) + "\n")
        out.flush()
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
