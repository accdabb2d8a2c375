"""The plant's one connection: a pymavlink connection read as raw bytes and framed by protocol.Codec.

pymavlink opens any connection string (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``, a serial
device); its own parser is not used. Raw bytes from ``conn.recv()`` go through
:class:`protocol.Codec`, one whole datagram at a time on UDP (a partial frame at the end of a
datagram is dropped) and as a byte stream on TCP and serial. Frames go out with ``conn.write()``,
one frame per datagram.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
from collections.abc import Iterable
from dataclasses import dataclass

# isort: off
import protocol.mavlink  # noqa: F401  (sets MAVLINK20 before pymavlink.mavutil is first imported)
from pymavlink import mavutil

# isort: on
from protocol.codec import Codec, Frame
from protocol.errors import ConfigError
from protocol.ids import AUTOPILOT_COMPID, AUTOPILOT_SYSID
from protocol.mavlink import MAVLinkMessage
from protocol.signing import signing_timestamp

__all__ = ["Endpoint", "Link", "parse_connect", "open_link", "DEFAULT_CONNECT"]

DEFAULT_CONNECT = "udpout:127.0.0.1:14550"
_OPTION = "--connect"
_DATAGRAM_SCHEMES = ("udpin", "udpout", "udp", "udpbcast")
_STREAM_SCHEMES = ("tcp", "tcpin")
_LISTEN_SCHEMES = ("udpin", "udp", "tcpin")
_READ_SIZE = 65536
_MAX_READS = 256  # datagrams (or stream reads) taken per call of Link.read
_USAGE = (
    "expected udpin:HOST:PORT, udpout:HOST:PORT, udpbcast:HOST:PORT, tcp:HOST:PORT, "
    "tcpin:HOST:PORT or a serial device path[,BAUD]"
)


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``--connect`` value."""

    text: str
    scheme: str  # one of the schemes above, or "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 115200

    @property
    def datagram(self) -> bool:
        return self.scheme in _DATAGRAM_SCHEMES

    @property
    def listens(self) -> bool:
        return self.scheme in _LISTEN_SCHEMES


def parse_connect(text: str) -> Endpoint:
    """Parse and check a connection string.

    Raises
    ------
    ConfigError
        Naming ``--connect``, for anything that is not a well-formed UDP/TCP address with a
        resolvable host and a port in 1-65535, or an existing serial device.
    """
    scheme, sep, rest = text.partition(":")
    if sep and scheme in _DATAGRAM_SCHEMES + _STREAM_SCHEMES:
        host, sep2, port_s = rest.rpartition(":")
        if not sep2 or not host or not port_s.isdigit():
            raise ConfigError(_OPTION, f"{text!r}: {scheme} needs HOST:PORT ({_USAGE})")
        port = int(port_s)
        if not 1 <= port <= 65535:
            raise ConfigError(_OPTION, f"{text!r}: port {port} outside 1-65535")
        try:
            socket.getaddrinfo(host, port, socket.AF_INET)
        except OSError as exc:
            raise ConfigError(_OPTION, f"{text!r}: cannot resolve host {host!r} ({exc})") from None
        return Endpoint(text, scheme, host=host, port=port)
    device, _, baud_s = text.partition(",")
    if device.startswith("/dev/") or device.upper().startswith("COM"):
        if baud_s and not baud_s.isdigit():
            raise ConfigError(_OPTION, f"{text!r}: baud rate {baud_s!r} is not a number")
        if device.startswith("/dev/") and not os.path.exists(device):
            raise ConfigError(_OPTION, f"{text!r}: no such serial device")
        return Endpoint(text, "serial", device=device, baud=int(baud_s) if baud_s else 115200)
    raise ConfigError(_OPTION, f"{text!r}: {_USAGE}")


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
        if self.codec.signing:
            self.codec.advance_signing_clock(signing_timestamp(time.time()))
        for m in msgs:
            buf = self.codec.encode(m)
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
        if self.endpoint.scheme == "tcpin":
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


def open_link(
    connect: str,
    *,
    source_system: int = AUTOPILOT_SYSID,
    source_component: int = AUTOPILOT_COMPID,
) -> Link:
    """Open ``connect`` (any pymavlink connection string) as system/component ours.

    Raises
    ------
    ConfigError
        Naming ``--connect``: malformed string, unresolvable host, port in use, device missing,
        connection refused.
    """
    ep = parse_connect(connect)
    if ep.listens:
        _check_port_free(ep)
    try:
        if ep.scheme == "serial":
            conn = mavutil.mavlink_connection(
                ep.device,
                baud=ep.baud,
                source_system=source_system,
                source_component=source_component,
            )
        else:
            conn = mavutil.mavlink_connection(
                connect, source_system=source_system, source_component=source_component, retries=0
            )
    except OSError as exc:  # refused, unreachable, serial.SerialException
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
