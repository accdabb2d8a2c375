"""Shared vocabulary of the companion and the plant: ids, modes, units, PWM mapping, framing, MCAP topics.

Nothing in this package does I/O; the processes' ``link`` modules own sockets and serial ports.
"""

from protocol import ids, pwm, topics, units
from protocol.codec import Codec, CodecCounters, Frame
from protocol.errors import (
    ConfigError,
    LocalProtocolError,
    ProtocolError,
    RemoteProtocolError,
)
from protocol.ids import PlaneMode
from protocol.pwm import RcChannelMap

__all__ = [
    "Codec",
    "CodecCounters",
    "ConfigError",
    "Frame",
    "LocalProtocolError",
    "PlaneMode",
    "ProtocolError",
    "RcChannelMap",
    "RemoteProtocolError",
    "ids",
    "pwm",
    "topics",
    "units",
]
