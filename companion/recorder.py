"""MCAP recording of every MAVLink frame and every controller tick, written by a separate process.

The loop's side only packs a record and writes it to a pipe (a few microseconds, never blocking when
``drop_when_busy``: a full pipe drops the record and counts it). A writer process
(:mod:`companion._mcap_writer`) decodes, encodes JSON, closes small zstd chunks and flushes at least
twice a second, so its work never competes with the loop for the GIL, a killed companion loses at
most the last flush interval (and, with ``gather_s``, what it had not handed over yet), and a full
disk stops the recording (reported once) but not the loop.
"""

from __future__ import annotations

import errno
import fcntl
import json
import marshal
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from companion import _mcap_writer
from companion._fork import ForkedChild, single_threaded
from companion._mcap_writer import (
    HEADER,
    KIND_FLUSH,
    KIND_JSON,
    KIND_META,
    KIND_REJECTED,
    KIND_RX,
    KIND_TX,
    STAMP,
)
from protocol import topics
from protocol.codec import Frame
from protocol.errors import ConfigError
from protocol.mavlink import MAVLinkMessage

__all__ = ["Recorder", "RecorderStats"]

WRITER_START = "fork"
"""How the writer process starts: ``"fork"``, a fork of this process, which has imported the writer's
code already (milliseconds; its CPU for a 30 s lockstep flight 0.2 s against 0.4 s exec'd), or
``"exec"``, a fresh ``python -m companion._mcap_writer`` (about 0.2 s of CPU for interpreter start
and imports). Fork is used only while this process is single-threaded (otherwise exec); the forked
writer freezes the objects it inherited (``gc.freeze``), so its collections leave them alone
(:class:`companion._fork.ForkedChild`, which the plan controller's solver process is started with too)."""

_PIPE_BUF = 4096  # writes up to this size are atomic on a pipe
_F_SETPIPE_SZ = 1031  # Linux fcntl: grow the pipe so bursts fit
_BATCH_MAX = 64 * 1024  # lossless mode: hand over what has gathered once it reaches this [bytes]


@dataclass
class RecorderStats:
    queued: int = 0  # records handed to the writer
    written: int = 0  # messages in the file (from the writer, at close)
    dropped: int = 0  # pipe full (drop_when_busy) or writer gone
    flushes: int = 0
    encode_errors: int = 0
    redacted: int = 0  # messages never recorded because they carry a key (SETUP_SIGNING)
    error: str | None = None
    live: dict[str, Any] | None = None  # the live view's figures (companion.live.LiveStats), if served
    live_url: str | None = None
    enqueue_ns_max: int = 0
    enqueue_ns_total: int = 0
    write_ns_max: int = 0  # worst single record in the writer process
    writer_cpu_s: float | None = None  # the writer process's CPU time (user + system) [s], at close
    writer_cpus: list[int] | None = None  # the CPUs the writer process may run on, at close (Linux)
    topics: dict[str, int] = field(default_factory=dict)


class Recorder:
    """Record to one MCAP file through a writer process.

    Parameters
    ----------
    path
        The MCAP file to create; an unusable path raises OSError here, at start-up.
    chunk_size
        Uncompressed chunk size [bytes]; small keeps each chunk close short (64 KiB: under 1 ms).
    flush_interval_s
        Longest time between flushes [s] (what a killed process can lose).
    drop_when_busy
        True for a control loop: never block; if the pipe is full the record is dropped and counted.
        False (tools, tests): block until the writer takes it, lose nothing.
    max_bytes
        Stop recording when the file would grow past this size [bytes] (0: no cap); the file stays
        readable up to there (``tools recover`` indexes it) and the loop is not affected.
    live
        ``[HOST:]PORT``: the writer process also serves every record, as it writes it, over the
        Foxglove WebSocket protocol (:mod:`companion.live`); a server that cannot start raises
        ConfigError naming ``--live``. The URL is in ``stats.live_url``.
    gather
        Without ``drop_when_busy``: keep records until :meth:`commit` (a loop calls it once per
        tick), :meth:`flush` or :meth:`close` and hand them over in one blocking write, instead of
        one write per record. With ``drop_when_busy`` records are always gathered.
    gather_s
        With ``gather``: :meth:`commit` hands the records over only once this long [s] has passed
        since the last hand-over (or 64 KiB have gathered), so that the writer wakes once per
        ``gather_s`` rather than once per tick (a lockstep flight ticks 30 times faster than real
        time: a wake-up per tick cost the writer about a fifth of its CPU). What a killed process
        can lose grows by as much. 0: every commit hands over.
    """

    def __init__(
        self,
        path: str,
        *,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 0.5,
        drop_when_busy: bool = False,
        max_bytes: int = 0,
        live: str | None = None,
        gather: bool = False,
        gather_s: float = 0.0,
    ) -> None:
        self.path = path
        self._gather = gather
        self._gather_s = gather_s if gather and not drop_when_busy else 0.0
        self._handed_over = time.monotonic()
        self.stats = RecorderStats()
        self._drop = drop_when_busy
        self._batch = bytearray()  # drop_when_busy: records gathered until commit(), one write each
        self._batch_records = 0
        self._closed = False
        self._failed = False
        writer_argv = [path, str(chunk_size), str(flush_interval_s), str(int(max_bytes)), live or ""]
        self._proc: ForkedChild | subprocess.Popen[bytes]
        if WRITER_START == "fork" and single_threaded():
            self._proc = ForkedChild(lambda: _mcap_writer.main(writer_argv), "companion._mcap_writer")
        else:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "companion._mcap_writer", *writer_argv],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, close_fds=True,
            )
        stdin, stdout = self._proc.stdin, self._proc.stdout
        assert stdin is not None and stdout is not None  # both are pipes
        ready = stdout.readline()
        try:
            status = json.loads(ready) if ready else {"ready": False, "error": "writer did not start"}
        except ValueError:
            status = {"ready": False, "error": ready.decode(errors="replace")}
        if not status.get("ready"):
            self._proc.wait(5)
            if status.get("option"):
                raise ConfigError(str(status["option"]), str(status.get("error")).split(": ", 1)[-1])
            raise OSError(errno.EIO, f"cannot record to {path!r}: {status.get('error')}")
        url = status.get("live")
        self.stats.live_url = str(url) if url else None
        self._fd = stdin.fileno()
        try:
            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, 1 << 20)
        except OSError:
            pass
        if drop_when_busy:
            os.set_blocking(self._fd, False)

    # -- called from the loop ------------------------------------------------------------------
    def _put(self, kind: int, payload: bytes, tail: bytes = b"") -> None:
        """One record of ``payload`` followed by ``tail`` (two parts: never joined into a third
        bytes object on the way to the batch)."""
        t0 = time.perf_counter_ns()
        if self._closed or self._failed:
            self.stats.dropped += 1
            return
        if self._gather and not self._drop:
            # lossless and gathered (lockstep): appended in place, handed over whole at commit() (a
            # blocking write, one wake-up of the writer per tick instead of one per record)
            b = self._batch
            b += HEADER.pack(len(payload) + len(tail), kind)
            b += payload
            b += tail
            self._batch_records += 1
            if len(b) >= _BATCH_MAX:
                self._hand_over()
        else:
            rec = HEADER.pack(len(payload) + len(tail), kind) + payload + tail
            if not self._drop:
                self._guarded(self._write_all, rec, 1)
            elif len(rec) > _PIPE_BUF:
                self._hand_over()
                os.set_blocking(self._fd, True)  # rare (metadata): a big record must not be split
                try:
                    self._guarded(self._write_all, rec, 1)
                finally:
                    os.set_blocking(self._fd, False)
            else:
                if len(self._batch) + len(rec) > _PIPE_BUF:
                    self._hand_over()
                self._batch += rec
                self._batch_records += 1
        dt = time.perf_counter_ns() - t0
        self.stats.enqueue_ns_total += dt
        if dt > self.stats.enqueue_ns_max:
            self.stats.enqueue_ns_max = dt

    def commit(self) -> None:
        """Hand the gathered records to the writer in one write (one wake-up of the writer per tick).

        The loop calls this once per tick. With ``drop_when_busy`` a full pipe drops the batch
        (counted); without, it blocks until the writer has taken it all, and with ``gather_s`` it
        hands over only once ``gather_s`` has passed since the last time. Records not yet handed
        over are by :meth:`flush` and :meth:`close`, or once they reach 64 KiB.
        """
        if not self._batch:
            return
        if self._gather_s > 0.0:
            now = time.monotonic()
            if now - self._handed_over < self._gather_s:
                return
            self._handed_over = now
        self._hand_over()

    def _hand_over(self) -> None:
        if not self._batch:
            return
        batch, n = bytes(self._batch), self._batch_records
        self._batch.clear()
        self._batch_records = 0
        if self._closed or self._failed:
            self.stats.dropped += n
            return
        self._guarded(self._write_once if self._drop else self._write_all, batch, n)

    def _guarded(self, write: Callable[[bytes], object], data: bytes, n: int) -> None:
        try:
            write(data)
            self.stats.queued += n
        except BlockingIOError:
            self.stats.dropped += n
        except OSError as exc:  # BrokenPipeError: the writer process is gone
            self._failed = True
            self.stats.dropped += n
            self.stats.error = self.stats.error or f"writer process gone: {exc}"

    def _write_once(self, rec: bytes) -> None:
        n = os.write(self._fd, rec)  # <= PIPE_BUF: all or nothing
        if n != len(rec):  # pragma: no cover - not possible for atomic pipe writes
            raise BlockingIOError

    def _write_all(self, rec: bytes) -> None:
        view = memoryview(rec)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def rx(self, frame: Frame, log_time_ns: int) -> None:
        """A received frame: a decoded message, or rejected input with its reason."""
        if frame.ok or (frame.msg is not None and frame.raw[:1] in (b"\xfd", b"\xfe")):
            self._put(KIND_RX, STAMP.pack(log_time_ns, 0), frame.raw)
        if not frame.ok:
            self._put(KIND_REJECTED, STAMP.pack(log_time_ns, 0) + marshal.dumps((frame.error or "", frame.raw[:512])))

    def tx(self, msg: MAVLinkMessage, raw: bytes, log_time_ns: int) -> None:
        """A sent message, as its exact bytes (``msg`` is the same frame decoded)."""
        self._put(KIND_TX, STAMP.pack(log_time_ns, 0), raw)

    def control(self, record: Mapping[str, Any], log_time_ns: int, publish_time_ns: int) -> None:
        rec = record if type(record) is dict else dict(record)  # marshal takes a dict, not a Mapping
        self._put(KIND_JSON, STAMP.pack(log_time_ns, publish_time_ns), marshal.dumps((topics.CONTROL, rec)))

    def event(self, kind: str, text: str, log_time_ns: int, data: dict[str, Any] | None = None) -> None:
        rec = {"kind": kind, "text": text, "data": data or {}}
        self._put(KIND_JSON, STAMP.pack(log_time_ns, log_time_ns) + marshal.dumps((topics.EVENTS, rec)))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._put(KIND_META, marshal.dumps((name, {str(k): str(v) for k, v in data.items()})))

    def flush(self) -> None:
        """Ask the writer to close the current chunk and flush now."""
        self._put(KIND_FLUSH, b"")
        self._hand_over()

    @property
    def failed(self) -> bool:
        return self._failed

    def close(self, timeout_s: float = 30.0) -> None:
        """Finish the file (summary and index), wait for the writer, collect its figures."""
        if self._closed:
            return
        if self._batch:
            os.set_blocking(self._fd, True)
            batch, n = bytes(self._batch), self._batch_records
            self._batch.clear()
            self._guarded(self._write_all, batch, n)
        self._closed = True
        try:
            os.set_blocking(self._fd, True)
            if self._proc.stdin is not None:
                self._proc.stdin.close()
        except OSError:
            pass
        self._proc.stdin = None  # closed: communicate() must not touch it
        try:
            out, _ = self._proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            out, _ = self._proc.communicate()
            self.stats.error = self.stats.error or "writer did not finish in time"
        for line in (out or b"").splitlines()[::-1]:
            try:
                st = json.loads(line)
            except ValueError:
                continue
            if isinstance(st, dict) and "written" in st:
                for k in ("written", "flushes", "encode_errors", "redacted", "write_ns_max", "topics", "live"):
                    setattr(self.stats, k, st.get(k, getattr(self.stats, k)))
                if st.get("cpu_s") is not None:
                    self.stats.writer_cpu_s = float(st["cpu_s"])
                if isinstance(st.get("cpus"), list):
                    self.stats.writer_cpus = [int(c) for c in st["cpus"]]
                if st.get("error"):
                    self.stats.error = st["error"]
                break

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
