"""A recorded flight sent live (``python -m tools replay --to`` / ``--live``): the sender, apart from the offline replay.

To an endpoint (:func:`replay_live`): the recorded vehicle side (``mavlink/raw/rx``) is re-sent byte
for byte to a pymavlink connection with the original log-time spacing scaled by 1/speed; frames that
arrived in one datagram (one log time) go out in one write.

Served (:func:`serve_live`): the whole recording, every topic, served to Foxglove over its WebSocket
protocol by the companion's own live server (``companion --live``), at the flight's pace / speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from protocol import topics
from protocol.errors import ConfigError
from tools.logs._chunks import iter_raw_messages
from tools.logs._mcapio import open_indexed
from tools.logs._progress import ProgressFn
from tools.logs.errors import ChunkError, DamagedFileError, LogInputError

__all__ = [
    "LiveResult",
    "rx_datagrams",
    "replay_live",
    "paced",
    "recorded_messages",
    "ServedResult",
    "serve_live",
    "open_endpoint",
]


# -- live ---------------------------------------------------------------------------------------
@dataclass
class LiveResult:
    frames: int = 0
    datagrams: int = 0
    bytes: int = 0
    recorded_span_s: float = 0.0
    wall_s: float = 0.0
    speed: float = 1.0
    max_late_us: float = 0.0  # worst lateness of a send against its schedule
    send_errors: int = 0


def rx_datagrams(path: str, progress: ProgressFn | None = None) -> list[tuple[int, bytes, int]]:
    """The recorded rx frames as datagrams: (log_time [ns], bytes, frames), in log-time order.

    Frames with equal log time arrived in one read (the companion stamps a whole datagram once),
    so they are joined back into one datagram.
    """
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogInputError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        _reader, summary = open_indexed(f, path)
        cids = {cid for cid, ch in summary.channels.items() if ch.topic == topics.RAW_RX}
        frames: list[tuple[int, bytes]] = []
        if cids:
            try:
                frames = [(lt, data) for _cid, lt, _pt, data in iter_raw_messages(f, summary, cids, progress)]
            except (ChunkError, ValueError) as exc:
                raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
    frames.sort(key=lambda x: x[0])
    out: list[tuple[int, bytes, int]] = []
    for lt, data in frames:
        if out and out[-1][0] == lt:
            t, b, n = out[-1]
            out[-1] = (t, b + data, n + 1)
        else:
            out.append((lt, data, 1))
    return out


def paced(
    log_times_ns: list[int],
    speed: float = 1.0,
    *,
    clock_ns: Callable[[], int] = time.monotonic_ns,
    sleep: Callable[[float], None] = time.sleep,
    spin_s: float = 0.002,
) -> Iterator[tuple[int, int]]:
    """Yield (index, lateness [ns]) of each of ``log_times_ns`` (ascending) when it is due.

    Deadline scheduling on ``clock_ns`` (deadline k = start + (t_k - t_0) / speed, never a relative
    sleep): sleep until ``spin_s`` before each deadline, then spin, so the OS's late wake-ups do not
    become timing error.
    """
    if not speed > 0:
        raise ConfigError("--speed", f"must be > 0, got {speed}")
    if not log_times_ns:
        return
    t0_rec = log_times_ns[0]
    spin_ns = int(spin_s * 1e9)
    start = clock_ns()
    for k, lt in enumerate(log_times_ns):
        deadline = start + int((lt - t0_rec) / speed)
        remaining = deadline - clock_ns()
        if remaining > spin_ns:
            sleep((remaining - spin_ns) / 1e9)
        while clock_ns() < deadline:
            pass
        yield k, clock_ns() - deadline


def replay_live(
    datagrams: list[tuple[int, bytes, int]],
    write: Callable[[bytes], Any],
    speed: float = 1.0,
    *,
    clock_ns: Callable[[], int] = time.monotonic_ns,
    sleep: Callable[[float], None] = time.sleep,
    spin_s: float = 0.002,
    progress: ProgressFn | None = None,
) -> LiveResult:
    """Send ``datagrams`` with ``write`` on their recorded spacing divided by ``speed`` (:func:`paced`)."""
    if not speed > 0:
        raise ConfigError("--speed", f"must be > 0, got {speed}")
    res = LiveResult(speed=speed)
    if not datagrams:
        return res
    res.recorded_span_s = (datagrams[-1][0] - datagrams[0][0]) / 1e9
    start = clock_ns()
    total = len(datagrams)
    for k, late in paced([d[0] for d in datagrams], speed, clock_ns=clock_ns, sleep=sleep, spin_s=spin_s):
        _lt, data, nframes = datagrams[k]
        try:
            write(data)
        except OSError:
            res.send_errors += 1
        res.max_late_us = max(res.max_late_us, late / 1e3)
        res.frames += nframes
        res.datagrams += 1
        res.bytes += len(data)
        if progress is not None and k % 256 == 0:
            progress(k, total)
    res.wall_s = (clock_ns() - start) / 1e9
    if progress is not None:
        progress(total, total)
    return res


# -- served to Foxglove -------------------------------------------------------------------------
@dataclass
class ServedResult:
    url: str = ""
    messages: int = 0
    topics: int = 0
    recorded_span_s: float = 0.0
    wall_s: float = 0.0
    speed: float = 1.0
    max_late_us: float = 0.0
    waited_s: float = 0.0  # for the first viewer
    live: dict[str, Any] = field(default_factory=dict)  # the server's figures (companion.live.LiveStats)


def recorded_messages(path: str, progress: ProgressFn | None = None) -> tuple[list[tuple[str, str, str, str, bytes]], list[tuple[int, str, bytes]]]:
    """Every channel of the file as (topic, message encoding, schema name, schema encoding, schema
    data), and every message as (log time [ns], topic, bytes), in log-time order (file order among equals)."""
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogInputError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        _reader, summary = open_indexed(f, path)
        channels = []
        topic_of: dict[int, str] = {}
        for cid, ch in sorted(summary.channels.items()):
            sc = summary.schemas.get(ch.schema_id)
            channels.append((ch.topic, ch.message_encoding, sc.name if sc else "", sc.encoding if sc else "",
                             bytes(sc.data) if sc else b""))
            topic_of[cid] = ch.topic
        try:
            msgs = [(lt, topic_of[cid], data) for cid, lt, _pt, data in iter_raw_messages(f, summary, None, progress)]
        except (ChunkError, ValueError) as exc:
            raise DamagedFileError(f"{path}: damaged chunk ({exc}); run 'python -m tools recover {path} FIXED.mcap'") from exc
    msgs.sort(key=lambda m: m[0])  # stable: file order among equal log times
    return channels, msgs


def serve_live(
    path: str,
    host: str,
    port: int,
    speed: float = 1.0,
    *,
    wait_viewer_s: float = 30.0,
    on_ready: Callable[[str], None] | None = None,
    progress: ProgressFn | None = None,
) -> ServedResult:
    """Serve the flight ``path`` over the Foxglove WebSocket protocol at its recorded pace / ``speed``.

    Every channel of the file is advertised as it is recorded (topic, encoding, schema) and every
    message sent at its log time (the clock clients are told follows it), from when the first
    viewer subscribes, or after ``wait_viewer_s`` without one. The server is the companion's own
    (:class:`companion.live.LiveServer`), so a replay looks to Foxglove exactly like the flight did.
    """
    from companion.live import LiveServer

    if not speed > 0:
        raise ConfigError("--speed", f"must be > 0, got {speed}")
    channels, msgs = recorded_messages(path, progress)
    res = ServedResult(speed=speed, messages=len(msgs), topics=len(channels))
    if msgs:
        res.recorded_span_s = (msgs[-1][0] - msgs[0][0]) / 1e9
    with LiveServer(host, port, name=f"rollpilot replay {path.rsplit('/', 1)[-1]}", clock=True) as srv:
        res.url = srv.url
        for topic, enc, sname, senc, sdata in channels:
            srv.channel(topic, enc, sname, senc, sdata)
        if on_ready is not None:
            on_ready(srv.url)
        t0 = time.monotonic()
        while srv.stats.subscriptions == 0 and time.monotonic() - t0 < wait_viewer_s:
            time.sleep(0.02)
        time.sleep(0.2 if srv.stats.subscriptions else 0.0)  # let a viewer subscribe to the rest of its topics
        res.waited_s = time.monotonic() - t0
        start = time.monotonic()
        last_clock = -1
        total = len(msgs)
        for k, late in paced([m[0] for m in msgs], speed):
            lt, topic, data = msgs[k]
            if lt - last_clock >= 50_000_000:  # the viewer's clock, 20 times a (recorded) second
                srv.time(lt)
                last_clock = lt
            srv.log(topic, data, lt)
            res.max_late_us = max(res.max_late_us, late / 1e3)
            if progress is not None and k % 256 == 0:
                progress(k, total)
        res.wall_s = time.monotonic() - start
        if progress is not None:
            progress(total, total)
        time.sleep(0.5)  # what is queued reaches the viewers before the server stops
        res.live = srv.summary()
    return res


def open_endpoint(connect: str, wait_peer_s: float) -> Any:
    import protocol.mavlink  # noqa: F401  (MAVLINK20 before mavutil)
    from pymavlink import mavutil  # isort: skip  (after protocol.mavlink)

    try:
        conn = mavutil.mavlink_connection(connect, source_system=255, source_component=190, autoreconnect=True)
    except Exception as exc:  # pymavlink raises plain exceptions for bad devices
        raise ConfigError("--to", f"cannot open {connect!r}: {exc}") from exc
    if connect.startswith("udpin:") or connect.startswith("udp:"):
        # a listening UDP socket can only answer: wait for the peer's first datagram
        deadline = time.monotonic() + wait_peer_s
        while getattr(conn, "last_address", None) is None:
            if time.monotonic() > deadline:
                conn.close()
                raise ConfigError("--to", f"{connect}: no peer sent anything within {wait_peer_s:g} s "
                                  "(a udpin endpoint can only send back to a peer that has sent first; use udpout:)")
            conn.recv_msg()
            time.sleep(0.01)
    return conn
