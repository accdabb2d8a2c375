"""The companion's MAVLink link: one connection, framed by protocol.Codec.

Network links are opened by pymavlink's ``mavutil``, except ``udpin``/``udpout``, which
:class:`protocol.udp.UdpEndpoint` opens as ``mavutil`` would (without importing it); a serial device (any
path, ``--baud`` or ``DEVICE,BAUD``, parsed by :mod:`protocol.connection` as the plant does) is
opened by :class:`protocol.serial_port.SerialPort`, which survives the device going away and
coming back (:attr:`Link.events` says when). This module reads raw bytes and frames them with the
project's codec, so hostile datagrams are handled whole and counted (see protocol.codec), and every
raw frame is available for the recording. :func:`serial_budget` says when a loop rate does not fit
a baud rate.
"""

from __future__ import annotations

import select
import socket
import time
from dataclasses import dataclass
from typing import Any

import protocol.mavlink  # noqa: F401  (sets MAVLINK20 before mavutil is imported)
from protocol.codec import Codec, Frame
from protocol.connection import Connection, Scheme, parse_connection, serial_load
from protocol.errors import ConfigError
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.serial_port import PortEvent, SerialPort
from protocol.signing import signing_timestamp
from protocol.udp import UdpEndpoint

__all__ = ["Link", "Received", "validate_connect_string", "serial_budget"]

@dataclass(frozen=True)
class Received:
    """A frame and the host wall-clock time it was read [ns since the Unix epoch]."""

    frame: Frame
    log_time_ns: int
    mono_ns: int


def validate_connect_string(connect: str, baud: int | None = None) -> Connection:
    """The parsed ``connect``; ConfigError naming ``--connect`` (or ``--baud``) when it cannot be one.

    The one parser both processes use (:func:`protocol.connection.parse_connection`): network
    schemes, or a serial device by any path (``/dev/serial/by-id/...``, a pty) with ``,BAUD``.
    """
    return parse_connection(connect, baud=baud)


def serial_budget(
    conn: Connection, rate_hz: float, *, uplink_msg_id: int, rc_channels_hz: float = 0.0, signed: bool = False
) -> list[str]:
    """Warnings when a loop at ``rate_hz`` and the messages it needs do not fit ``conn``'s baud rate.

    Downlink (autopilot to companion): ATTITUDE at the loop rate, SERVO_OUTPUT_RAW at 10 Hz,
    RC_CHANNELS at ``rc_channels_hz`` (the engage switch), HEARTBEAT and SYS_STATUS at 1 Hz.
    Uplink: one ``uplink_msg_id`` (RC_CHANNELS_OVERRIDE or MANUAL_CONTROL) per tick. More than 80 %
    of the line (8N1) is reported: frames then queue (latency) and drop. Network links: none.
    """
    if not conn.serial:
        return []
    d = dialect
    down = serial_load(conn.baud, {
        d.MAVLINK_MSG_ID_ATTITUDE: rate_hz,
        d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
        d.MAVLINK_MSG_ID_RC_CHANNELS: rc_channels_hz,
        d.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        d.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    }, signed=signed)
    up = serial_load(conn.baud, {uplink_msg_id: rate_hz}, signed=signed)
    out = []
    for what, load in (("autopilot to companion", down), ("companion to autopilot", up)):
        if not load.fits():
            out.append(
                f"{what} needs {load.needed_bytes_s:.0f} B/s at {rate_hz:g} Hz, {100 * load.fraction:.0f} % of "
                f"what {conn.baud} baud carries ({load.capacity_bytes_s:.0f} B/s, 8N1): frames will queue and "
                "drop; use a faster --baud (and SERIALn_BAUD on the autopilot, e.g. 921600 and 921) or a lower --rate"
            )
    return out


def _check_port_free(conn: Connection) -> None:
    """Fail with a clear message when a listening port is taken.

    pymavlink binds udpin with SO_REUSEADDR, which on Linux lets a second process bind the same UDP
    port and silently split the traffic; a probe bind without it tells whether anyone holds the port.
    """
    if not conn.listens:
        return
    host, port = conn.host, conn.port
    stype = socket.SOCK_DGRAM if conn.datagram else socket.SOCK_STREAM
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
        A connection string (:mod:`protocol.connection`): network, or a serial device by any path.
    source_system, source_component
        Our MAVLink ids.
    baud
        ``--baud`` when given (None: ``DEVICE,BAUD`` or the shared default); ignored for network links.
    flow_control
        Serial: RTS/CTS hardware flow control.

    Attributes
    ----------
    events
        Serial only: the device was lost or is back (:class:`protocol.serial_port.PortEvent`),
        for the scheduler to hand to the pilot and the recording.
    """

    def __init__(
        self, connect: str, source_system: int, source_component: int, baud: int | None = None,
        *, flow_control: bool = False,
    ) -> None:
        self.connection = validate_connect_string(connect, baud)
        self.connect = connect
        self.port: SerialPort | None = None
        self.conn: Any = None  # the pymavlink connection when not on serial (pymavlink is untyped)
        self.events: list[PortEvent] = []
        self.send_errors = 0
        if self.connection.serial:
            try:
                self.port = SerialPort(self.connection, flow_control=flow_control)
            except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
                raise ConfigError("--connect", f"cannot open {self.connection.device}: {exc}") from None
            self.datagram = False
            self.codec = Codec(source_system, source_component, datagram=False)
            return
        _check_port_free(self.connection)
        try:
            if self.connection.scheme in (Scheme.UDPIN, Scheme.UDPOUT):
                self.conn = UdpEndpoint(self.connection.host, self.connection.port,
                                        listen=self.connection.scheme is Scheme.UDPIN)
                self.datagram = True
            else:
                from pymavlink import mavutil  # the other network links (imported when used)

                self.conn = mavutil.mavlink_connection(
                    self.connection.pymavlink(), source_system=source_system, source_component=source_component,
                    autoreconnect=True,
                )
                self.datagram = isinstance(self.conn, (mavutil.mavudp, mavutil.mavmcast))
        except OSError as exc:
            raise ConfigError("--connect", f"cannot open {connect!r}: {exc.strerror or exc}") from exc
        except Exception as exc:  # pymavlink raises plain exceptions for strings it cannot open
            raise ConfigError("--connect", f"cannot open {connect!r}: {exc}") from exc
        if self.datagram:
            # a burst (or a flood) should wait in the kernel rather than be dropped there unseen;
            # the kernel caps this at net.core.rmem_max
            try:
                self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            except OSError:
                pass
        self.codec = Codec(source_system, source_component, datagram=self.datagram)

    @property
    def connected(self) -> bool:
        """False while a serial device is lost."""
        return self.port is None or self.port.connected

    def setup_signing(self, key: bytes, *, require_signed_input: bool = False, link_id: int = 1) -> None:
        """Sign everything we send with ``key``; with ``require_signed_input``, drop unsigned input."""
        self.codec.setup_signing(
            key, link_id=link_id, timestamp=signing_timestamp(time.time()), allow_unsigned=not require_signed_input
        )

    def fileno(self) -> int | None:
        if self.port is not None:
            return self.port.fileno()
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until input may be ready or ``timeout_s`` passes; True if readable."""
        if timeout_s < 0:
            timeout_s = 0.0
        if self.port is not None:
            ok = self.port.wait_readable(timeout_s)
            self._take_port_events()
            return ok
        fd = self.fileno()
        if fd is None:
            time.sleep(max(0.0, min(timeout_s, 0.001)))
            return True
        r, _, _ = select.select([fd], [], [], timeout_s)
        return bool(r)

    def _take_port_events(self) -> None:
        if self.port is not None and self.port.events:
            self.events += self.port.events
            self.port.events.clear()

    def _chunks(self, max_reads: int) -> list[bytes]:
        if self.port is not None:
            out = self.port.read()
            self._take_port_events()
            return out
        out = []
        for _ in range(max_reads):
            try:
                data = self.conn.recv(4096) if not self.datagram else self.conn.recv()
            except OSError:
                break
            if not data:
                break
            if isinstance(data, str):
                data = data.encode("latin-1")
            out.append(bytes(data))
        return out

    def poll(self, max_reads: int = 256) -> list[Received]:
        """Read everything waiting (without blocking) and return it framed, in arrival order."""
        out: list[Received] = []
        for data in self._chunks(max_reads):
            t_ns = time.time_ns()
            m_ns = time.monotonic_ns()
            for frame in self.codec.feed(data):
                out.append(Received(frame, t_ns, m_ns))
        return out

    def send(self, msg: MAVLinkMessage) -> tuple[bytes, int]:
        """Pack and send ``msg``; return the bytes sent and the wall time [ns] they left."""
        if self.codec.signing:
            self.codec.advance_signing_clock(signing_timestamp(time.time()))
        buf = self.codec.encode(msg)
        t_ns = time.time_ns()
        if self.port is not None:
            if not self.port.write(buf):
                self.send_errors += 1
            self._take_port_events()
            return buf, t_ns
        try:
            self.conn.write(buf)
        except OSError:
            self.send_errors += 1
        return buf, t_ns

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            return
        try:
            self.conn.close()
        except OSError:
            pass
