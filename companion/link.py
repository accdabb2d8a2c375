"""The companion's MAVLink link: one pymavlink connection, framed by protocol.Codec.

pymavlink's ``mavutil`` opens every kind of connection string (udpin/udpout/tcp/tcpin/serial); this
module reads raw bytes from it and frames them with the project's codec, so hostile datagrams are
handled whole and counted (see protocol.codec), and every raw frame is available for the recording.
"""

from __future__ import annotations

import select
import socket
import time
from dataclasses import dataclass

import protocol.mavlink  # noqa: F401  (sets MAVLINK20 before mavutil is imported)
from protocol.codec import Codec, Frame
from protocol.connection import parse_connection
from protocol.errors import ConfigError
from protocol.mavlink import MAVLinkMessage
from protocol.signing import signing_timestamp

from pymavlink import mavutil  # noqa: E402  isort: skip

__all__ = ["Link", "Received", "validate_connect_string"]

_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


@dataclass(frozen=True)
class Received:
    """A frame and the host wall-clock time it was read [ns since the Unix epoch]."""

    frame: Frame
    log_time_ns: int
    mono_ns: int


def validate_connect_string(connect: str) -> None:
    """Raise ConfigError naming ``--connect`` when ``connect`` cannot be a connection string.

    The one parser both processes use (:func:`protocol.connection.parse_connection`): network
    schemes, or a serial device by any path (``/dev/serial/by-id/...``, a pty) with ``,BAUD``.
    """
    parse_connection(connect)


def _check_port_free(connect: str) -> None:
    """Fail with a clear message when a listening port is taken.

    pymavlink binds udpin with SO_REUSEADDR, which on Linux lets a second process bind the same UDP
    port and silently split the traffic; a probe bind without it tells whether anyone holds the port.
    """
    kind = connect.split(":", 1)[0]
    if kind not in ("udpin", "tcpin"):
        return
    host, port = connect.split(":", 1)[1].rsplit(":", 1)
    stype = socket.SOCK_DGRAM if kind == "udpin" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, stype) as probe:
        try:
            probe.bind((host, int(port)))
        except OSError as exc:
            raise ConfigError("--connect", f"cannot listen on {host}:{port}: {exc.strerror} (is another companion or GCS using it?)") from None


class Link:
    """A MAVLink connection that returns framed, timestamped input and sends packed messages.

    Parameters
    ----------
    connect
        Any pymavlink connection string.
    source_system, source_component
        Our MAVLink ids.
    baud
        Serial baud rate (ignored for network links).
    """

    def __init__(self, connect: str, source_system: int, source_component: int, baud: int = 57600) -> None:
        validate_connect_string(connect)
        self.connect = connect
        _check_port_free(connect)
        try:
            self.conn = mavutil.mavlink_connection(
                connect, baud=baud, source_system=source_system, source_component=source_component,
                autoreconnect=True,
            )
        except OSError as exc:
            raise ConfigError("--connect", f"cannot open {connect!r}: {exc.strerror or exc}") from exc
        except Exception as exc:  # pymavlink raises plain exceptions for bad serial devices etc.
            raise ConfigError("--connect", f"cannot open {connect!r}: {exc}") from exc
        self.datagram = isinstance(self.conn, (mavutil.mavudp, mavutil.mavmcast))
        if self.datagram:
            # a burst (or a flood) should wait in the kernel rather than be dropped there unseen;
            # the kernel caps this at net.core.rmem_max
            try:
                self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            except OSError:
                pass
        self.codec = Codec(source_system, source_component, datagram=self.datagram)
        self.send_errors = 0

    def setup_signing(self, key: bytes, *, require_signed_input: bool = False, link_id: int = 1) -> None:
        """Sign everything we send with ``key``; with ``require_signed_input``, drop unsigned input."""
        self.codec.setup_signing(
            key, link_id=link_id, timestamp=signing_timestamp(time.time()), allow_unsigned=not require_signed_input
        )

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until input may be ready or ``timeout_s`` passes; True if readable."""
        fd = self.fileno()
        if fd is None:
            time.sleep(max(0.0, min(timeout_s, 0.001)))
            return True
        if timeout_s < 0:
            timeout_s = 0.0
        r, _, _ = select.select([fd], [], [], timeout_s)
        return bool(r)

    def poll(self, max_reads: int = 256) -> list[Received]:
        """Read everything waiting (without blocking) and return it framed, in arrival order."""
        out: list[Received] = []
        for _ in range(max_reads):
            try:
                data = self.conn.recv(4096) if not self.datagram else self.conn.recv()
            except OSError:
                break
            if not data:
                break
            if isinstance(data, str):
                data = data.encode("latin-1")
            t_ns = time.time_ns()
            m_ns = time.monotonic_ns()
            for frame in self.codec.feed(bytes(data)):
                out.append(Received(frame, t_ns, m_ns))
        return out

    def send(self, msg: MAVLinkMessage) -> tuple[bytes, int]:
        """Pack and send ``msg``; return the bytes sent and the wall time [ns] they left."""
        if self.codec.signing:
            self.codec.advance_signing_clock(signing_timestamp(time.time()))
        buf = self.codec.encode(msg)
        t_ns = time.time_ns()
        try:
            self.conn.write(buf)
        except OSError:
            self.send_errors += 1
        return buf, t_ns

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass



