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

from companion.mcap_file import RecordingFile, Tee
from protocol.process import leave_pinned_cpu

__all__ = ["KIND_RX", "KIND_REJECTED", "KIND_TX", "KIND_JSON", "KIND_META", "KIND_FLUSH", "HEADER", "WRITER_BESIDE_ENV",
           "main"]

WRITER_BESIDE_ENV = "ROLLPILOT_WRITER_BESIDE"
"""Set (non-empty): the writer of a pinned lockstep flight goes back to the CPUs the flight had, beside
the pair, as it did before it stayed on the pair's CPU; ``python -m tools bench --only flight``
flies it so to compare the two."""

HEADER = struct.Struct("<IB")
STAMP = struct.Struct("<qq")  # log_time_ns, publish_time_ns (0: none)
KIND_RX, KIND_REJECTED, KIND_TX, KIND_JSON, KIND_META, KIND_FLUSH = range(1, 7)


class _PipeWriter:
    """The records of the pipe, written through the one :class:`RecordingFile`."""

    def __init__(self, path: str, chunk_size: int, live: Tee | None = None) -> None:
        self.out = RecordingFile(path, library="rollpilot-companion", chunk_size=chunk_size, tee=live)
        self.stats = self.out.stats  # the file's counts, and the process's own beside them
        self.stats.update({"encode_errors": 0, "write_ns_max": 0, "error": None})

    def handle(self, kind: int, payload: bytes) -> None:
        if kind in (KIND_RX, KIND_TX):
            lt, _ = STAMP.unpack_from(payload)
            raw = payload[STAMP.size:]
            direction = "rx" if kind == KIND_RX else "tx"
            if self.out.frame_fast(direction, raw, lt):
                return
            frames = self.out.frame(direction, raw, lt)
            if frames is not None and not any(fr.msg is not None for fr in frames):
                # the loop sends only frames it decoded; the bytes are kept, and why this parse refused them
                self.out.rejected("undecodable frame", raw, lt)
        elif kind == KIND_REJECTED:
            lt, _ = STAMP.unpack_from(payload)
            reason, raw = marshal.loads(payload[STAMP.size:])
            self.out.rejected(reason, raw, lt)
        elif kind == KIND_JSON:
            lt, pt = STAMP.unpack_from(payload)
            topic, rec = marshal.loads(payload[STAMP.size:])
            self.out.json_record(topic, rec, lt, pt)
        elif kind == KIND_META:
            name, data = marshal.loads(payload)
            self.out.metadata(name, data)
        elif kind == KIND_FLUSH:
            self.flush()

    def flush(self) -> None:
        self.out.flush()

    def finish(self) -> None:
        self.out.finish()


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
    live_addr = argv[4] if len(argv) > 4 else ""
    # Ctrl-C in a terminal, and a service manager's or `timeout`'s SIGTERM, reach the whole process
    # group: the writer outlives them and finishes the file when the companion closes the pipe (or
    # dies, which closes it too), so a stop never leaves it without its index
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    try:
        os.nice(10)  # below the control loop: woken by its writes, it must not preempt it
    except OSError:
        pass
    # on a lockstep pair's one CPU (tools.cpu) it stays there, at nice 10: it catches up in a few
    # long reads while the pair takes turns, and the flight costs a fifth less CPU in all than with
    # the writer beside it on another CPU (docs/design.md, "CPU per flight")
    if os.environ.get(WRITER_BESIDE_ENV):
        leave_pinned_cpu()
    if max_bytes > 0:
        # a size cap (an SD card's worth, say): past it writes fail with EFBIG, handled like a full disk
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
    out = sys.stdout
    live = None
    if live_addr:
        # the live view (companion --live): a second consumer of every record, served from this
        # process so a viewer never reaches the loop; foxglove-sdk is imported only here
        from companion.live import LiveServer, parse_live_address
        from protocol.errors import ConfigError

        try:
            live = LiveServer(*parse_live_address(live_addr), name="rollpilot companion")
        except ConfigError as exc:
            out.write(json.dumps({"ready": False, "option": exc.option, "error": str(exc)}) + "\n")
            out.flush()
            return 1
    try:
        fw = _PipeWriter(path, chunk_size, live)
    except OSError as exc:
        out.write(json.dumps({"ready": False, "error": f"{exc.strerror or exc}"}) + "\n")
        out.flush()
        return 1
    out.write(json.dumps({"ready": True, "live": live.url if live is not None else None}) + "\n")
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
    if live is not None:
        live.close()
        fw.stats["live"] = live.summary()
    ru = resource.getrusage(resource.RUSAGE_SELF)
    fw.stats["cpu_s"] = ru.ru_utime + ru.ru_stime  # this process's own CPU, for the flight's cost figures
    if hasattr(os, "sched_getaffinity"):
        fw.stats["cpus"] = sorted(os.sched_getaffinity(0))
    try:
        out.write(json.dumps(fw.stats) + "\n")
        out.flush()
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
