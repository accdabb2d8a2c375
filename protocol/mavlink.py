"""The MAVLink 2 dialect this project speaks (ArduPilot's), imported once with MAVLINK20 set.

``MAVLINK20=1`` must be in the environment before ``pymavlink.mavutil`` is first imported, or its
connections silently frame MAVLink 1; importing this module first guarantees that. It also names
this dialect as ``mavutil``'s (``MAVLINK_DIALECT``, unless the environment names one): without it
``mavutil`` imports its ``all`` dialect at import (about 20 ms of CPU per process), which nothing here
uses (our links frame and parse with :mod:`protocol.codec`; ``mavutil`` only opens the sockets).
"""

import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink.dialects.v20 import ardupilotmega as dialect  # noqa: E402

__all__ = ["dialect", "MAVLinkMessage", "message_class"]

MAVLinkMessage = dialect.MAVLink_message


def message_class(name: str) -> type[Any]:
    """The pymavlink message class for a message NAME (e.g. ``"ATTITUDE"``).

    Typed ``type[Any]``: pymavlink ships no type information, so its generated fields
    (``fieldnames``, ``fieldtypes``, ...) cannot be named in a type.
    """
    msg_id = getattr(dialect, f"MAVLINK_MSG_ID_{name}")
    cls: type[Any] = dialect.mavlink_map[msg_id]
    return cls
