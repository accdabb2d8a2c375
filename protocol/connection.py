"""Connection strings, parsed: one typed value for ``--connect`` (and ``--baud``) on both processes.

Pure: no sockets, no file system, no name lookups. The processes' ``link`` modules open what this
module describes (and check there that a host resolves, a port is free, a device exists).

Accepted, the way pymavlink spells them:

- ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send), ``udp:HOST:PORT`` (pymavlink's alias of
  udpin), ``udpbcast:HOST:PORT``, ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen);
- a serial device, any path: ``/dev/ttyACM0``, ``/dev/serial/by-id/usb-...-if00``, a pseudo-terminal
  or symlink anywhere (``ptys/autopilot``), ``COM7`` on Windows; optionally followed by ``,BAUD``
  (pymavlink's ``DEVICE,BAUD``), which is the same as ``--baud BAUD``.

:data:`DEFAULT_BAUD` is the one default of both processes (57600: ArduPilot's default for its
telemetry ports, SERIALn_BAUD = 57; companions are usually wired at 921600, which a user sets with
``--baud`` and SERIALn_BAUD = 921). :func:`serial_load` tells whether a set of message rates fits a
baud rate (8N1 framing: 10 bits on the wire per byte).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum

from protocol.errors import ConfigError
from protocol.mavlink import dialect

__all__ = [
    "DEFAULT_BAUD",
    "MAX_BAUD",
    "MIN_BAUD",
    "Scheme",
    "Connection",
    "parse_connection",
    "frame_bytes",
    "LinkLoad",
    "serial_load",
    "USAGE",
]

DEFAULT_BAUD = 57600
MIN_BAUD = 50
MAX_BAUD = 20_000_000
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
MAVLINK2_OVERHEAD = 12  # header 10 + checksum 2
SIGNATURE_BYTES = 13

USAGE = (
    "expected udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, udpbcast:HOST:PORT, "
    "tcp:HOST:PORT, tcpin:HOST:PORT, or a serial device path (e.g. /dev/ttyACM0, "
    "/dev/serial/by-id/..., COM7) with an optional ,BAUD"
)
_NETWORKISH = re.compile(r"^([A-Za-z][A-Za-z0-9_-]*):([^,]*):(\d*)$")  # a scheme-like word, e.g. a mistyped "udp-in"


class Scheme(str, Enum):
    """What kind of link a connection string names."""

    UDPIN = "udpin"
    UDPOUT = "udpout"
    UDP = "udp"
    UDPBCAST = "udpbcast"
    TCP = "tcp"
    TCPIN = "tcpin"
    SERIAL = "serial"


_DATAGRAM = (Scheme.UDPIN, Scheme.UDPOUT, Scheme.UDP, Scheme.UDPBCAST)
_LISTEN = (Scheme.UDPIN, Scheme.UDP, Scheme.TCPIN)
_NETWORK = {s.value: s for s in Scheme if s is not Scheme.SERIAL}


@dataclass(frozen=True)
class Connection:
    """A parsed connection string.

    Attributes
    ----------
    text
        What the user wrote.
    scheme
        The kind of link.
    host, port
        Network address (empty / 0 for serial).
    device, baud
        Serial device path and baud rate (empty / 0 for network links).
    """

    text: str
    scheme: Scheme
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def datagram(self) -> bool:
        return self.scheme in _DATAGRAM

    @property
    def listens(self) -> bool:
        return self.scheme in _LISTEN

    @property
    def serial(self) -> bool:
        return self.scheme is Scheme.SERIAL

    @property
    def stream(self) -> bool:
        """A byte stream (TCP or serial), framed across reads."""
        return not self.datagram

    def pymavlink(self) -> str:
        """The string to hand to ``pymavlink.mavutil.mavlink_connection`` (device without baud)."""
        if self.serial:
            return self.device
        return f"{self.scheme.value}:{self.host}:{self.port}"

    def describe(self) -> str:
        return f"{self.device} at {self.baud} baud" if self.serial else self.pymavlink()


def _baud(value: str | int, option: str, text: str) -> int:
    try:
        b = int(value)
    except (TypeError, ValueError):
        raise ConfigError(option, f"{text!r}: baud rate {value!r} is not a whole number") from None
    if not MIN_BAUD <= b <= MAX_BAUD:
        raise ConfigError(option, f"{text!r}: baud rate {b} outside {MIN_BAUD}-{MAX_BAUD}")
    return b


def parse_connection(
    text: str, *, baud: int | None = None, option: str = "--connect"
) -> Connection:
    """Parse ``text`` (and an explicit ``--baud``) into a :class:`Connection`.

    Parameters
    ----------
    text
        The connection string.
    baud
        ``--baud`` when the user gave it, else None (then ``DEVICE,BAUD`` or :data:`DEFAULT_BAUD`).
    option
        Option name for error messages.

    Raises
    ------
    ConfigError
        Naming ``option`` (or ``--baud``): empty string, unknown scheme, missing host or port,
        port outside 1-65535, a URL (``udp://...``), a baud rate that is not a number in range, or
        ``DEVICE,BAUD`` disagreeing with ``--baud``.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(option, f"empty connection string ({USAGE})")
    if text != text.strip():
        raise ConfigError(option, f"{text!r}: leading or trailing blanks")
    if "://" in text:
        raise ConfigError(
            option, f"{text!r}: URLs are not pymavlink connection strings ({USAGE})"
        )
    scheme_word, sep, rest = text.partition(":")
    if sep and scheme_word.lower() in _NETWORK:
        scheme = _NETWORK[scheme_word.lower()]
        host, sep2, port_s = rest.rpartition(":")
        if not sep2 or not host or not port_s:
            raise ConfigError(option, f"{text!r}: {scheme.value} needs HOST:PORT ({USAGE})")
        if not port_s.isdigit():
            raise ConfigError(option, f"{text!r}: port {port_s!r} is not a number")
        port = int(port_s)
        if not 1 <= port <= 65535:
            raise ConfigError(option, f"{text!r}: port {port} outside 1-65535")
        return Connection(text, scheme, host=host, port=port)
    m = _NETWORKISH.match(text)
    if m and not re.match(r"^[A-Za-z]:[\\/]", text):
        raise ConfigError(option, f"{text!r}: unknown scheme {m.group(1)!r} ({USAGE})")
    device, comma, tail = text.rpartition(",")
    if comma and tail.strip().isdigit():
        inline = _baud(tail, option, text)
        if baud is not None and int(baud) != inline:
            raise ConfigError(
                "--baud", f"{baud} disagrees with the {inline} in {text!r}; give the rate once"
            )
    else:
        device = text
        inline = None
    if not device:
        raise ConfigError(option, f"{text!r}: no device before the baud rate ({USAGE})")
    rate = inline if inline is not None else (DEFAULT_BAUD if baud is None else baud)
    return Connection(text, Scheme.SERIAL, device=device, baud=_baud(rate, "--baud", text))


def frame_bytes(msg_id: int, *, signed: bool = False) -> int:
    """Longest MAVLink 2 frame of message ``msg_id`` [bytes] (payload at full length).

    Raises
    ------
    KeyError
        For an id the dialect does not know.
    """
    cls = dialect.mavlink_map[msg_id]
    payload: int = cls.unpacker.size  # the struct of the full payload, extensions included
    return MAVLINK2_OVERHEAD + payload + (SIGNATURE_BYTES if signed else 0)


@dataclass(frozen=True)
class LinkLoad:
    """Bytes per second a set of message rates needs against what a baud rate carries."""

    baud: int
    needed_bytes_s: float
    capacity_bytes_s: float

    @property
    def fraction(self) -> float:
        """needed / capacity (1.0 = the line is full)."""
        return self.needed_bytes_s / self.capacity_bytes_s

    def fits(self, headroom: float = 0.8) -> bool:
        """True when the load uses at most ``headroom`` of the line."""
        return self.fraction <= headroom


def serial_load(
    baud: int, rates_hz: Mapping[int, float] | Iterable[tuple[int, float]], *, signed: bool = False
) -> LinkLoad:
    """The :class:`LinkLoad` of sending each ``msg_id`` at ``rate_hz`` over ``baud`` (8N1).

    Parameters
    ----------
    baud
        Line rate [bit/s].
    rates_hz
        ``{msg_id: rate_hz}`` or ``(msg_id, rate_hz)`` pairs for one direction of the link.
    signed
        Frames carry the 13-byte MAVLink 2 signature.
    """
    items = rates_hz.items() if isinstance(rates_hz, Mapping) else rates_hz
    needed = sum(rate * frame_bytes(mid, signed=signed) for mid, rate in items if rate > 0)
    return LinkLoad(int(baud), float(needed), baud / BITS_PER_BYTE)
