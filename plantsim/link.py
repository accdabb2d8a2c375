"""The plant's one connection, read as raw bytes and framed by protocol.Codec.

Network links (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``) are opened by pymavlink (``udpin:`` and
``udpout:`` by :class:`protocol.udp.UdpEndpoint`, as pymavlink opens them); serial devices
(any path: ``/dev/ttyACM0``, a ``/dev/serial/by-id/...`` symlink, a pseudo-terminal anywhere, with
``--baud`` or ``DEVICE,BAUD``, parsed by :mod:`protocol.connection`) are opened here with pyserial,
because the plant must survive the device going away: a read or write error, or a readable device
that gives no data (a USB adapter pulled, the other end of a pty closed), closes the port, says so
once, and the link tries to open the same path again every :data:`REOPEN_EVERY_S` until it is
back; the plant keeps flying meanwhile. pymavlink's own parser is not used: raw bytes go through
:class:`protocol.Codec`, one whole datagram at a time on UDP (a partial frame at the end of a
datagram is dropped) and as a byte stream on TCP and serial. On serial, frames wait in a bounded
transmit queue (:data:`SERIAL_TX_QUEUE_BYTES`) that drains as fast as the line takes them; a frame
that does not fit is dropped whole and counted, as an autopilot does when a port has no room.
"""

from __future__ import annotations

import errno
import heapq
import math
import os
import random
import select
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

# isort: off
import protocol.mavlink  # noqa: F401  (sets MAVLINK20 before pymavlink.mavutil is first imported)

# isort: on
from protocol.codec import Codec, Frame
from protocol.connection import Connection, Scheme, parse_connection
from protocol.errors import ConfigError
from protocol.ids import AUTOPILOT_COMPID, AUTOPILOT_SYSID
from protocol.mavlink import MAVLinkMessage
from protocol.serial_port import REOPEN_EVERY_S, PortEventKind, SerialPort
from protocol.signing import signing_timestamp
from protocol.udp import UdpEndpoint

__all__ = [
    "Endpoint",
    "FaultyLink",
    "LinkFaults",
    "Link",
    "parse_connect",
    "open_link",
    "DEFAULT_CONNECT",
    "REOPEN_EVERY_S",
    "SERIAL_TX_QUEUE_BYTES",
]

DEFAULT_CONNECT = "udpout:127.0.0.1:14550"
SERIAL_TX_QUEUE_BYTES = 4096
_OPTION = "--connect"
_READ_SIZE = 65536
_MAX_READS = 256  # datagrams (or stream reads) taken per call of Link.read

#: A parsed ``--connect`` (kept under its old name).
Endpoint = Connection


def parse_connect(text: str, baud: int | None = None) -> Connection:
    """Parse ``text`` (with ``--baud``) and check what can be checked before opening it.

    Raises
    ------
    ConfigError
        Naming ``--connect`` (or ``--baud``): malformed string (see
        :func:`protocol.connection.parse_connection`), a host that does not resolve, a serial
        device path that does not exist.
    """
    ep = parse_connection(text, baud=baud)
    if ep.serial:
        if not ep.device.upper().startswith("COM") and not os.path.exists(ep.device):
            raise ConfigError(_OPTION, f"{text!r}: no such serial device {ep.device!r}")
        return ep
    try:
        socket.getaddrinfo(ep.host, ep.port, socket.AF_INET)
    except OSError as exc:
        raise ConfigError(_OPTION, f"{text!r}: cannot resolve host {ep.host!r} ({exc})") from None
    return ep


def _check_port_free(ep: Endpoint) -> None:
    """Bind the listening address without SO_REUSEADDR to find a port already taken."""
    kind = socket.SOCK_DGRAM if ep.datagram else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((ep.host, ep.port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError(
                    _OPTION, f"{ep.text!r}: port {ep.port} is already in use"
                ) from None
            raise ConfigError(
                _OPTION, f"{ep.text!r}: cannot listen on {ep.host}:{ep.port} ({exc})"
            ) from None



def _frames(codec: Codec, msgs: Iterable[MAVLinkMessage]) -> Iterator[bytes]:
    """Each message encoded, the signing clock advanced once first (both links send this way)."""
    if codec.signing:
        codec.advance_signing_clock(signing_timestamp(time.time()))
    for m in msgs:
        yield codec.encode(m)

class Link:
    """One open connection with its codec. Use :func:`open_link` to make one.

    Attributes
    ----------
    codec
        The :class:`protocol.Codec` framing this link (its ``counters`` count everything).
    closed
        True once a stream peer has gone (TCP client EOF) or :meth:`close` was called.
    """

    def __init__(self, conn: Any, endpoint: Endpoint, codec: Codec) -> None:
        self.conn = conn
        self.endpoint = endpoint
        self.codec = codec
        self.closed = False
        self.peer_closed = False

    def fileno(self) -> int | None:
        return None if self.closed else self.conn.fd

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] for input; True if there may be some."""
        fd = self.fileno()
        if fd is None:
            return False
        try:
            r, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(r)

    def read(self) -> list[Frame]:
        """Everything readable now, framed (good and rejected frames, in order)."""
        frames: list[Frame] = []
        for data in self.recv_raw():
            frames += self.codec.feed(data)
        return frames

    def recv_raw(self) -> list[bytes]:
        """Everything readable now, unframed: one item per datagram (or per stream read)."""
        chunks: list[bytes] = []
        if self.closed:
            return chunks
        for i in range(_MAX_READS):
            before = getattr(self.conn, "port", None)
            try:
                data = self.conn.recv(_READ_SIZE)
            except OSError:
                if not self.endpoint.datagram:
                    self._peer_gone()
                break
            if not data:
                if (
                    i == 0
                    and not self.endpoint.datagram
                    and getattr(self.conn, "port", None) is before
                ):
                    self._peer_gone()  # readable but empty: the stream peer closed
                break
            chunks.append(bytes(data))
        return chunks

    def send(self, msgs: Iterable[MAVLinkMessage]) -> None:
        """Encode and write each message (one write, so one datagram, per frame)."""
        if self.closed:
            return
        write = self.conn.write
        for buf in _frames(self.codec, msgs):
            try:
                write(buf)  # as write_raw, without a call per frame
            except OSError:
                pass

    def write_raw(self, buf: bytes) -> None:
        """Write one encoded frame (one datagram on UDP)."""
        if self.closed:
            return
        try:
            self.conn.write(buf)
        except OSError:
            pass  # a peer that is not there yet (udpout) or has gone; counted as sent

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.conn.close()
            except OSError:
                pass

    def _peer_gone(self) -> None:
        if self.endpoint.scheme.value == "tcpin":
            # back to listening for the next client (pymavlink keeps the dead socket otherwise)
            port = getattr(self.conn, "port", None)
            if port is not None:
                port.close()
            self.conn.port = None
            self.conn.fd = self.conn.listen.fileno()
            # a fresh stream parser for the next client, same counters and sequence
            old = self.codec
            self.codec = Codec(old.mav.srcSystem, old.mav.srcComponent, datagram=False)
            self.codec.counters = old.counters
            self.codec.mav.seq = old.mav.seq
            return
        self.peer_closed = True
        self.close()


class SerialLink:
    """A serial device as the plant's link: framed input, a bounded transmit queue, reopen on loss.

    Same interface as :class:`Link` (``codec``, ``closed``, ``peer_closed``, :meth:`wait`,
    :meth:`read`, :meth:`send`, :meth:`close`), plus :attr:`notices`: lines for the operator
    (device lost, back) that the server prints, and :attr:`reopened`, set when the device came
    back (the server then says HEARTBEAT at once). The device and its reopen policy are
    :class:`protocol.serial_port.SerialPort`, the companion's too.

    Parameters
    ----------
    endpoint
        The parsed serial connection (device path and baud rate).
    codec
        The stream codec.
    clock
        Monotonic clock [s] for the reopen schedule.
    """

    def __init__(
        self, endpoint: Connection, codec: Codec, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.endpoint = endpoint
        self.codec = codec
        self.closed = False
        self.peer_closed = False  # a serial link never ends by itself
        self.notices: list[str] = []
        # the same codec goes on after a reopen: a frame cut by the loss is resynchronised over and counted
        self.port = SerialPort(endpoint, clock=clock, tx_queue_bytes=SERIAL_TX_QUEUE_BYTES,
                               read_size=_READ_SIZE, max_reads=_MAX_READS)

    @property
    def connected(self) -> bool:
        return self.port.connected

    @property
    def losses(self) -> int:
        return self.port.losses

    @property
    def tx_dropped(self) -> int:
        return self.port.tx_dropped

    @property
    def reopened(self) -> bool:
        return self.port.reopened

    @reopened.setter
    def reopened(self, value: bool) -> None:
        self.port.reopened = value

    def fileno(self) -> int | None:
        return self.port.fileno()

    def _say(self) -> None:
        for ev in self.port.events:
            self.notices.append(f"plantsim: warning: {ev.text}, the simulation keeps running"
                                if ev.kind is PortEventKind.LOST else f"plantsim: {ev.text}")
        self.port.events.clear()

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] for input (or, while the device is lost, for the next try)."""
        if self.closed:
            return False
        readable = self.port.wait_readable(timeout_s)
        self._say()
        return readable

    def read(self) -> list[Frame]:
        """Everything readable now, framed; a vanished device is noticed here."""
        frames: list[Frame] = []
        for data in self.recv_raw():
            frames += self.codec.feed(data)
        return frames

    def recv_raw(self) -> list[bytes]:
        """Everything readable now, unframed (one item per read of the device)."""
        if self.closed:
            return []
        chunks = self.port.read()
        self._say()
        return chunks

    def send(self, msgs: Iterable[MAVLinkMessage]) -> None:
        """Queue each message's frame (dropped whole when the queue is full) and write what fits."""
        if self.closed:
            return
        for buf in _frames(self.codec, msgs):  # encoded (and counted as sent) even while lost
            self.port.write(buf)
        self._say()

    def write_raw(self, buf: bytes) -> None:
        """Queue one encoded frame and write what fits."""
        if not self.closed:
            self.port.write(buf)
            self._say()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.port.close()


@dataclass(frozen=True)
class LinkFaults:
    """What an imperfect link does to each frame, the same in each direction (``--link-*``).

    Parameters
    ----------
    loss
        Probability [0, 1] that a frame is lost (``--link-loss``).
    delay_ms
        Mean one-way delay [ms] added to every frame (``--link-delay-ms``).
    jitter_ms
        Each frame's delay is ``delay_ms`` plus a uniform draw in ``[-jitter_ms, +jitter_ms]``,
        never below zero (``--link-jitter-ms``); frames then overtake one another, as on a real
        radio link or netem with jitter.
    duplicate
        Probability that a frame is delivered twice, each copy with its own delay
        (``--link-duplicate``).
    corrupt
        Probability that one bit of a frame's payload or checksum is flipped
        (``--link-corrupt``): the receiver's CRC check rejects it. The header is left alone, so one
        corrupted frame is one rejected frame (a hit in the length byte would also desynchronise
        a stream parser).
    start_s
        The faults begin at this simulated time [s] (``--link-faults-from``); before it the link is
        perfect, so a companion can configure itself and engage before the link degrades.
    """

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    start_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "corrupt"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ConfigError(f"--link-{name}", f"must be a probability in [0, 1], got {v!r}")
        for name in ("delay_ms", "jitter_ms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 60_000.0):
                raise ConfigError(f"--link-{name.replace('_', '-')}", f"must be in [0, 60000] ms, got {v!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ConfigError("--link-faults-from", f"must be a time >= 0 s, got {self.start_s!r}")

    @property
    def active(self) -> bool:
        return any((self.loss, self.delay_ms, self.jitter_ms, self.duplicate, self.corrupt))

    @property
    def worst_delay_s(self) -> float:
        return (self.delay_ms + self.jitter_ms) / 1000.0

    def describe(self) -> str:
        parts = []
        if self.loss:
            parts.append(f"{100 * self.loss:g} % lost")
        if self.delay_ms or self.jitter_ms:
            parts.append(f"delay {self.delay_ms:g} +- {self.jitter_ms:g} ms")
        if self.duplicate:
            parts.append(f"{100 * self.duplicate:g} % duplicated")
        if self.corrupt:
            parts.append(f"{100 * self.corrupt:g} % corrupted")
        when = f" from {self.start_s:g} s" if self.start_s else ""
        return f"link faults each way{when}: " + ", ".join(parts)


@dataclass
class FaultCounters:
    """What one direction's fault layer did (frames offered to it, and their fates)."""

    offered: int = 0
    lost: int = 0
    duplicated: int = 0
    corrupted: int = 0
    delivered: int = 0
    reordered: int = 0  # delivered before a frame offered earlier (jitter)

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


class _FaultChannel:
    """One direction of :class:`FaultyLink`: each frame's fate drawn from its own seeded generator,
    delayed frames held in a heap until due (wall clock)."""

    def __init__(self, faults: LinkFaults, rng: random.Random) -> None:
        self.faults = faults
        self.rng = rng
        self.on = faults.start_s <= 0.0  # set by the owner once simulated time reaches start_s
        self.counters = FaultCounters()
        self._heap: list[tuple[float, int, bytes]] = []
        self._n = 0
        self._last_order = -1

    def offer(self, data: bytes, now_s: float) -> None:
        f, rng = self.faults, self.rng
        if not self.on:  # before --link-faults-from: a perfect link, no draws
            heapq.heappush(self._heap, (now_s, self._n, data))
            self._n += 1
            return
        self.counters.offered += 1
        # one draw of each kind per frame, in a fixed order, so a seed gives the same fates
        lost = rng.random() < f.loss
        dup = rng.random() < f.duplicate
        bad = rng.random() < f.corrupt
        if lost:
            self.counters.lost += 1
            return
        if bad:
            data = self._corrupt(data)
            self.counters.corrupted += 1
        copies = 2 if dup else 1
        if dup:
            self.counters.duplicated += 1
        for _ in range(copies):
            delay = f.delay_ms + (rng.uniform(-f.jitter_ms, f.jitter_ms) if f.jitter_ms else 0.0)
            heapq.heappush(self._heap, (now_s + max(0.0, delay) / 1000.0, self._n, data))
            self._n += 1

    def _corrupt(self, data: bytes) -> bytes:
        b = bytearray(data)
        head = 10 if b[:1] == b"\xfd" else 6  # MAVLink 2 / 1 header length
        lo = head if len(b) > head else 0
        i = self.rng.randrange(lo, len(b)) if b else 0
        if b:
            b[i] ^= 1 << self.rng.randrange(8)
        return bytes(b)

    def due(self, now_s: float) -> list[bytes]:
        out = []
        while self._heap and self._heap[0][0] <= now_s:
            _t, order, data = heapq.heappop(self._heap)
            if order < self._last_order:
                self.counters.reordered += 1
            self._last_order = max(self._last_order, order)
            out.append(data)
        self.counters.delivered += len(out)
        return out

    def next_due(self) -> float | None:
        return self._heap[0][0] if self._heap else None


class FaultyLink:
    """A link with :class:`LinkFaults` in both directions, implemented here (netem needs root).

    Wraps an open :class:`Link` or :class:`SerialLink` (``inner``) and offers the same interface.
    Input: each datagram (or stream read) is lost, corrupted, duplicated or delayed before the
    codec sees it, so the plant's own counters see what a faulty radio would deliver. Output: each
    encoded frame likewise before it is written. Delays are on the wall clock in both ``--clock``
    modes (a radio's delay does not care how fast simulated time runs). The two directions draw
    from generators seeded by ``seed`` (``--seed``) and the direction, so a seed gives the same
    sequence of fates; None draws unpredictably.
    """

    def __init__(
        self,
        inner: Link | SerialLink,
        faults: LinkFaults,
        seed: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.inner = inner
        self.faults = faults
        self._clock = clock
        self.uplink = _FaultChannel(faults, random.Random(None if seed is None else f"{seed}:uplink"))
        self.downlink = _FaultChannel(faults, random.Random(None if seed is None else f"{seed}:downlink"))
        self.sim_time_s: Callable[[], float] = lambda: 0.0  # the server sets the autopilot's clock

    def _switch_on(self) -> None:
        if not self.downlink.on and self.sim_time_s() >= self.faults.start_s:
            self.uplink.on = self.downlink.on = True

    @property
    def codec(self) -> Codec:
        return self.inner.codec

    @property
    def closed(self) -> bool:
        return self.inner.closed

    @property
    def peer_closed(self) -> bool:
        return self.inner.peer_closed

    def fileno(self) -> int | None:
        return self.inner.fileno()

    def counters(self) -> dict[str, dict[str, int]]:
        """What each direction did: ``{"uplink": ..., "downlink": ...}`` (uplink: into the plant)."""
        return {"uplink": self.uplink.counters.as_dict(), "downlink": self.downlink.counters.as_dict()}

    def _flush_out(self, now_s: float) -> None:
        for buf in self.downlink.due(now_s):
            self.inner.write_raw(buf)

    def wait(self, timeout_s: float) -> bool:
        """Wait for input or a delayed input frame falling due; delayed output goes out meanwhile."""
        now = self._clock()
        self._flush_out(now)
        if self.uplink.next_due() is not None and self.uplink.next_due() <= now:  # type: ignore[operator]
            return True
        until = now + max(0.0, timeout_s)
        for t in (self.uplink.next_due(), self.downlink.next_due()):
            if t is not None:
                until = min(until, t)
        readable = self.inner.wait(max(0.0, until - now))
        now = self._clock()
        self._flush_out(now)
        due = self.uplink.next_due()
        return readable or (due is not None and due <= now)

    def read(self) -> list[Frame]:
        """What the faulty link delivers now, framed."""
        now = self._clock()
        self._switch_on()
        if not self.inner.closed and self.inner.wait(0.0):
            for data in self.inner.recv_raw():
                self.uplink.offer(data, now)
        frames: list[Frame] = []
        for data in self.uplink.due(now):
            frames += self.inner.codec.feed(data)
        self._flush_out(now)
        return frames

    def send(self, msgs: Iterable[MAVLinkMessage]) -> None:
        """Encode each message (counted as sent) and hand its frame to the faulty downlink."""
        if self.inner.closed:
            return
        now = self._clock()
        self._switch_on()
        for buf in _frames(self.inner.codec, msgs):
            self.downlink.offer(buf, now)
        self._flush_out(now)

    def close(self) -> None:
        self.inner.close()


def open_link(
    connect: str,
    *,
    baud: int | None = None,
    source_system: int = AUTOPILOT_SYSID,
    source_component: int = AUTOPILOT_COMPID,
) -> Link | SerialLink:
    """Open ``connect`` (a connection string; ``baud`` from ``--baud``) as system/component ours.

    Raises
    ------
    ConfigError
        Naming ``--connect``: malformed string, unresolvable host, port in use, device missing or
        not openable, connection refused.
    """
    ep = parse_connect(connect, baud)
    if ep.serial:
        codec = Codec(source_system, source_component, datagram=False)
        try:
            return SerialLink(ep, codec)
        except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
            raise ConfigError(_OPTION, f"{connect!r}: cannot open {ep.device}: {exc}") from None
    if ep.listens:
        _check_port_free(ep)
    try:
        conn: Any
        if ep.scheme in (Scheme.UDPIN, Scheme.UDPOUT):
            conn = UdpEndpoint(ep.host, ep.port, listen=ep.scheme is Scheme.UDPIN)
        else:
            from pymavlink import mavutil  # the other network links (imported when used)

            conn = mavutil.mavlink_connection(
                ep.pymavlink(),
                source_system=source_system,
                source_component=source_component,
                retries=0,
            )
    except OSError as exc:  # refused, unreachable
        raise ConfigError(_OPTION, f"{connect!r}: {exc.strerror or exc}") from None
    except Exception as exc:  # whatever else pymavlink raises for a string it cannot open
        raise ConfigError(_OPTION, f"{connect!r}: {exc}") from None
    if ep.datagram:
        grow_receive_buffer(conn)
    return Link(conn, ep, Codec(source_system, source_component, datagram=ep.datagram))


def grow_receive_buffer(conn: Any, size: int = 4 << 20) -> None:
    """Ask for a large UDP receive buffer, so a burst (or a flood) waits in the kernel, not dropped.

    The default (about 200 KiB) holds only a couple of hundred small datagrams; the kernel caps the
    request at ``net.core.rmem_max``.
    """
    port = getattr(conn, "port", None)
    if port is not None:
        try:
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
        except OSError:
            pass
