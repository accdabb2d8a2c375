"""The plant's one connection, read as raw bytes and framed by protocol.Codec.

Network links (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``) are opened by pymavlink; serial devices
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
import os
import select
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

# isort: off
import protocol.mavlink  # noqa: F401  (sets MAVLINK20 before pymavlink.mavutil is first imported)
from pymavlink import mavutil

# isort: on
from protocol.codec import Codec, Frame
from protocol.connection import Connection, parse_connection
from protocol.errors import ConfigError
from protocol.ids import AUTOPILOT_COMPID, AUTOPILOT_SYSID
from protocol.mavlink import MAVLinkMessage
from protocol.signing import signing_timestamp

__all__ = [
    "Endpoint",
    "Link",
    "parse_connect",
    "open_link",
    "DEFAULT_CONNECT",
    "REOPEN_EVERY_S",
    "SERIAL_TX_QUEUE_BYTES",
]

DEFAULT_CONNECT = "udpout:127.0.0.1:14550"
REOPEN_EVERY_S = 0.5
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

    def __init__(self, conn: mavutil.mavfile, endpoint: Endpoint, codec: Codec) -> None:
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
        if self.closed:
            return frames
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
            frames += self.codec.feed(bytes(data))
        return frames

    def send(self, msgs: Iterable[MAVLinkMessage]) -> None:
        """Encode and write each message (one write, so one datagram, per frame)."""
        if self.closed:
            return
        for buf in _frames(self.codec, msgs):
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
    back (the server then says HEARTBEAT at once).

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
        self.reopened = False
        self.notices: list[str] = []
        self.tx_dropped = 0
        self.losses = 0
        self._clock = clock
        self._port: Any = None  # a serial.Serial while open (pyserial has no type information)
        self._fd: int | None = None
        self._tx = bytearray()
        self._next_try = 0.0
        self._down = False  # lost and not yet heard from again (one notice per outage)
        self._open()

    @property
    def connected(self) -> bool:
        return self._fd is not None

    def _open(self) -> None:
        import serial  # pyserial; imported here so network-only runs do not need it

        port = serial.Serial(
            self.endpoint.device,
            self.endpoint.baud,
            timeout=0,
            write_timeout=0,
            rtscts=False,
            dsrdtr=False,
            xonxoff=False,
        )
        self._port = port
        self._fd = port.fileno()
        os.set_blocking(self._fd, False)

    def _lost(self, why: str) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except (OSError, ValueError):
                pass
        self._port = None
        self._fd = None
        self._tx.clear()
        if not self._down:
            self._down = True
            self.losses += 1
            self.notices.append(
                f"plantsim: warning: serial device {self.endpoint.device} lost ({why}); "
                f"trying to reopen it every {REOPEN_EVERY_S:g} s, the simulation keeps running"
            )
        self._next_try = self._clock() + REOPEN_EVERY_S

    def _try_reopen(self) -> None:
        now = self._clock()
        if now < self._next_try:
            return
        self._next_try = now + REOPEN_EVERY_S
        try:
            self._open()
        except (OSError, ValueError):
            return  # not back yet (serial.SerialException is an OSError)
        # the same codec goes on: a frame cut by the loss is resynchronised over and counted;
        # "back" is said when the device delivers data (a path that opens but hangs up at once,
        # like a pty whose other end is gone, is still lost)
        self.reopened = True

    def fileno(self) -> int | None:
        return self._fd

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] for input (or, while the device is lost, for the next try)."""
        if self.closed:
            return False
        if self._fd is None:
            delay = max(0.0, min(timeout_s, self._next_try - self._clock()))
            if delay > 0.0:
                time.sleep(delay)
            self._try_reopen()
            return False
        try:
            r, _, _ = select.select([self._fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError) as exc:
            self._lost(str(exc))
            return False
        return bool(r)

    def read(self) -> list[Frame]:
        """Everything readable now, framed; a vanished device is noticed here."""
        frames: list[Frame] = []
        if self.closed or self._fd is None:
            return frames
        for i in range(_MAX_READS):
            try:
                data = os.read(self._fd, _READ_SIZE)
            except BlockingIOError:
                break
            except OSError as exc:
                self._lost(exc.strerror or str(exc))
                break
            if not data:
                if i == 0:
                    self._lost("readable but no data: unplugged, or the other end closed")
                break
            if self._down:
                self._down = False
                self.notices.append(f"plantsim: serial device {self.endpoint.device} is back")
            frames += self.codec.feed(data)
        self._flush()
        return frames

    def send(self, msgs: Iterable[MAVLinkMessage]) -> None:
        """Queue each message's frame (dropped whole when the queue is full) and write what fits."""
        if self.closed:
            return
        for buf in _frames(self.codec, msgs):  # encoded (and counted as sent) even while lost
            if self._fd is None:
                continue
            if len(self._tx) + len(buf) > SERIAL_TX_QUEUE_BYTES:
                self.tx_dropped += 1
                continue
            self._tx += buf
        self._flush()

    def _flush(self) -> None:
        if self._fd is None or not self._tx:
            return
        try:
            n = os.write(self._fd, self._tx)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(exc.strerror or str(exc))
            return
        del self._tx[:n]

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self._port is not None:
                try:
                    self._port.close()
                except (OSError, ValueError):
                    pass
            self._port = None
            self._fd = None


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


def grow_receive_buffer(conn: mavutil.mavfile, size: int = 4 << 20) -> None:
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
