"""Shared vocabulary of the companion and the plant: ids, modes, units, PWM mapping, framing, MCAP topics.

Its vocabulary does no I/O (ids, units, PWM, framing, the model file's and the recording's layouts);
two modules hold the transports both processes open the same way, used through the processes'
``link`` modules, which own them: :mod:`protocol.udp` (the ``udpin:``/``udpout:`` sockets) and
:mod:`protocol.serial_port` (a serial device, reopened when it comes back).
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
