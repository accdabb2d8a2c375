"""MCAP recording of every MAVLink frame and every controller tick, written off the loop's thread.

The loop only appends to a bounded queue (about a microsecond); a writer thread encodes JSON, adds
messages, closes chunks (small chunks: a default 1 MiB zstd chunk close blocks 5-14 ms) and flushes at
least once a second, so a killed process loses at most about a second. When the disk is full or the
file cannot be written the error is reported once, the loop goes on, and what was flushed stays readable.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from mcap.writer import CompressionType, Writer

from protocol import topics
from protocol.codec import Frame
from protocol.mavlink import MAVLinkMessage
from protocol.schema import json_schema_for, message_to_json_dict

__all__ = ["Recorder", "RecorderStats", "CONTROL_SCHEMA", "vehicle_time_ns"]

_STOP = object()
_NEVER_RECORDED = frozenset({"SETUP_SIGNING"})  # carries a signing key: never written to the file

CONTROL_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "companion.control",
    "description": "One controller tick: what the loop saw, computed and sent",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "description": "tick number since start"},
        "t_s": {"type": "number", "description": "loop time [s] (vehicle time in lockstep)"},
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
    "properties": {
        "reason": {"type": "string"},
        "length": {"type": "integer"},
        "data_hex": {"type": "string"},
    },
    "required": ["reason", "length", "data_hex"],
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


@dataclass
class RecorderStats:
    queued: int = 0
    written: int = 0
    dropped: int = 0  # queue full, or after a write error
    flushes: int = 0
    encode_errors: int = 0
    redacted: int = 0  # messages never recorded because they carry a key (SETUP_SIGNING)
    error: str | None = None
    enqueue_ns_max: int = 0
    enqueue_ns_total: int = 0
    write_ns_max: int = 0  # worst single add/flush in the writer thread
    topics: dict[str, int] = field(default_factory=dict)


class Recorder:
    """Record to one MCAP file from any thread; all file work happens in a writer thread.

    Parameters
    ----------
    path
        The MCAP file to create.
    chunk_size
        Uncompressed chunk size [bytes]; small keeps each chunk close short.
    flush_interval_s
        Longest time between flushes [s] (what a killed process can lose).
    queue_max
        Items the queue holds before new ones are dropped (and counted).
    """

    def __init__(
        self,
        path: str,
        *,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 0.5,
        queue_max: int = 200_000,
    ) -> None:
        self.path = path
        self.stats = RecorderStats()
        self._flush_interval_s = flush_interval_s
        self._q: queue.Queue = queue.Queue(maxsize=queue_max)
        self._file = open(path, "wb")  # fails here, at start-up, when the path is unusable
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="rollpilot-companion")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._failed = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # -- called from the loop: cheap, never blocks ----------------------------------------------
    def _put(self, item: tuple) -> None:
        t0 = time.perf_counter_ns()
        if self._failed or self._closed:
            self.stats.dropped += 1
            return
        try:
            self._q.put_nowait(item)
            self.stats.queued += 1
        except queue.Full:
            self.stats.dropped += 1
        dt = time.perf_counter_ns() - t0
        self.stats.enqueue_ns_total += dt
        if dt > self.stats.enqueue_ns_max:
            self.stats.enqueue_ns_max = dt

    def rx(self, frame: Frame, log_time_ns: int) -> None:
        """A received frame (good or rejected)."""
        self._put(("rx", frame, log_time_ns))

    def tx(self, msg: MAVLinkMessage, raw: bytes, log_time_ns: int) -> None:
        """A sent message and its exact bytes."""
        self._put(("tx", msg, raw, log_time_ns))

    def control(self, record: dict[str, Any], log_time_ns: int, publish_time_ns: int) -> None:
        self._put(("json", topics.CONTROL, "companion.control", CONTROL_SCHEMA, record, log_time_ns, publish_time_ns))

    def event(self, kind: str, text: str, log_time_ns: int, data: dict[str, Any] | None = None) -> None:
        rec = {"kind": kind, "text": text, "data": data or {}}
        self._put(("json", topics.EVENTS, "companion.event", EVENT_SCHEMA, rec, log_time_ns, log_time_ns))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._put(("meta", name, dict(data)))

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, finish the file (summary and index) and close it."""
        if self._closed:
            return
        self._closed = True
        try:
            self._q.put(_STOP, timeout=timeout_s)
        except queue.Full:
            pass
        self._thread.join(timeout_s)

    @property
    def failed(self) -> bool:
        return self._failed

    # -- writer thread --------------------------------------------------------------------------
    def _schema_id(self, name: str, schema: dict[str, Any]) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._writer.register_schema(
                name=name, encoding=topics.JSONSCHEMA_ENCODING, data=json.dumps(schema).encode()
            )
            self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema_name: str | None, schema: dict[str, Any] | None, encoding: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema_id(schema_name, schema) if schema_name and schema is not None else 0
            cid = self._writer.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
            self._channels[topic] = cid
        return cid

    def _add(self, topic: str, cid: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=data, publish_time=publish_time_ns)
        self.stats.written += 1
        self.stats.topics[topic] = self.stats.topics.get(topic, 0) + 1

    def _write_msg(self, prefix: str, raw_topic: str, msg: MAVLinkMessage, raw: bytes, log_time_ns: int) -> None:
        name = msg.get_type()
        if name in _NEVER_RECORDED:
            self.stats.redacted += 1
            return
        pub = vehicle_time_ns(msg) or log_time_ns
        if raw:
            cid = self._channel(raw_topic, None, None, topics.MAVLINK_ENCODING)
            self._add(raw_topic, cid, raw, log_time_ns, pub)
        topic = prefix + name
        try:
            schema = json_schema_for(name)
        except (AttributeError, KeyError):  # UNKNOWN_<id>: no definition; record the fields we have
            schema = {"type": "object", "title": f"mavlink.{name}"}
        cid = self._channel(topic, f"mavlink.{name}", schema, topics.JSON_ENCODING)
        body = json.dumps(message_to_json_dict(msg), separators=(",", ":"), allow_nan=False).encode()
        self._add(topic, cid, body, log_time_ns, pub)

    def _handle(self, item: tuple) -> None:
        kind = item[0]
        if kind == "rx":
            _, frame, t_ns = item
            if frame.msg is not None:
                self._write_msg(topics.RX_PREFIX, topics.RAW_RX, frame.msg, frame.raw, t_ns)
            if not frame.ok:
                rec = {"reason": frame.error or "", "length": len(frame.raw), "data_hex": frame.raw[:512].hex()}
                cid = self._channel(topics.REJECTED_RX, "mavlink.rejected", REJECTED_SCHEMA, topics.JSON_ENCODING)
                self._add(topics.REJECTED_RX, cid, json.dumps(rec).encode(), t_ns, t_ns)
        elif kind == "tx":
            _, msg, raw, t_ns = item
            self._write_msg(topics.TX_PREFIX, topics.RAW_TX, msg, raw, t_ns)
        elif kind == "json":
            _, topic, schema_name, schema, rec, t_ns, pub = item
            cid = self._channel(topic, schema_name, schema, topics.JSON_ENCODING)
            body = json.dumps(_finite(rec), separators=(",", ":"), allow_nan=False, default=_json_default).encode()
            self._add(topic, cid, body, t_ns, pub)
        elif kind == "meta":
            _, name, data = item
            self._writer.add_metadata(name, data)

    def _fail(self, exc: BaseException) -> None:
        self._failed = True
        self.stats.error = f"{type(exc).__name__}: {exc}"

    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._q.get(timeout=self._flush_interval_s / 2)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None and not self._failed:
                t0 = time.perf_counter_ns()
                try:
                    self._handle(item)
                except OSError as exc:
                    self._fail(exc)
                except (ValueError, TypeError):
                    self.stats.encode_errors += 1
                dt = time.perf_counter_ns() - t0
                self.stats.write_ns_max = max(self.stats.write_ns_max, dt)
            elif item is not None:
                self.stats.dropped += 1
            now = time.monotonic()
            if not self._failed and now - last_flush >= self._flush_interval_s:
                last_flush = now
                try:
                    self._writer.flush()
                    self.stats.flushes += 1
                except OSError as exc:
                    self._fail(exc)
        # drain anything left after STOP
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                break
            if item is not _STOP and not self._failed:
                try:
                    self._handle(item)
                except OSError as exc:
                    self._fail(exc)
                except (ValueError, TypeError):
                    self.stats.encode_errors += 1
        try:
            if not self._failed:
                self._writer.finish()
        except OSError as exc:
            self._fail(exc)
        finally:
            try:
                self._file.close()
            except OSError as exc:
                if not self._failed:
                    self._fail(exc)


def _finite(v: Any) -> Any:
    """``v`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _json_default(o: Any) -> Any:
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
