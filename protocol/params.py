"""ArduPilot parameter names, types, defaults and ranges that the plant serves and the companion reads.

Values travel in ``PARAM_VALUE.param_value`` (a float) with ``param_type`` set, using ArduPilot's
"cast" encoding: an integer parameter is sent as the float equal to its value (not its bytes). The
table order here is the parameter index order the plant uses for ``PARAM_REQUEST_READ`` by index
and for ``PARAM_REQUEST_LIST``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from protocol.errors import ConfigError
from protocol.mavlink import dialect

__all__ = [
    "ParamType",
    "ParamSpec",
    "PARAMS",
    "PARAM_BY_NAME",
    "PARAM_ID_LEN",
    "RC_PARAM_CHANNELS",
    "SERVO_PARAM_CHANNELS",
    "SYSID_MYGCS",
    "RC_OVERRIDE_TIME",
    "LIM_ROLL_CD",
    "RCMAP_ROLL",
    "RCMAP_PITCH",
    "RCMAP_THROTTLE",
    "RCMAP_YAW",
    "rc_param",
    "servo_param",
    "param_id_str",
    "param_id_bytes",
    "coerce_value",
]

PARAM_ID_LEN = 16  # PARAM_VALUE.param_id is char[16], NUL-padded, not NUL-terminated when full
RC_PARAM_CHANNELS = 16  # ArduPilot has RC1..RC16 (override channels 17-18 map to nothing)
SERVO_PARAM_CHANNELS = 4  # SERVO1 aileron, SERVO2 elevator, SERVO3 throttle, SERVO4 rudder

SYSID_MYGCS = "SYSID_MYGCS"
RC_OVERRIDE_TIME = "RC_OVERRIDE_TIME"
LIM_ROLL_CD = "LIM_ROLL_CD"
RCMAP_ROLL = "RCMAP_ROLL"
RCMAP_PITCH = "RCMAP_PITCH"
RCMAP_THROTTLE = "RCMAP_THROTTLE"
RCMAP_YAW = "RCMAP_YAW"


class ParamType(IntEnum):
    """``MAV_PARAM_TYPE`` values used by ArduPilot parameters."""

    INT8 = dialect.MAV_PARAM_TYPE_INT8
    INT16 = dialect.MAV_PARAM_TYPE_INT16
    INT32 = dialect.MAV_PARAM_TYPE_INT32
    REAL32 = dialect.MAV_PARAM_TYPE_REAL32

    @property
    def is_integer(self) -> bool:
        return self is not ParamType.REAL32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, wire type, default and the closed range of values it accepts."""

    name: str
    type: ParamType
    default: float
    minimum: float
    maximum: float
    units: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if len(self.name) > PARAM_ID_LEN:
            raise ConfigError(self.name, f"parameter names are at most {PARAM_ID_LEN} characters")
        if not (self.minimum <= self.default <= self.maximum):
            raise ConfigError(
                self.name, f"default {self.default} outside [{self.minimum}, {self.maximum}]"
            )


def rc_param(channel: int, suffix: str) -> str:
    """``RC<channel>_<suffix>``, e.g. ``rc_param(1, "TRIM") == "RC1_TRIM"``."""
    return f"RC{channel}_{suffix}"


def servo_param(channel: int, suffix: str) -> str:
    """``SERVO<channel>_<suffix>``, e.g. ``servo_param(1, "MAX") == "SERVO1_MAX"``."""
    return f"SERVO{channel}_{suffix}"


def _build_table() -> tuple[ParamSpec, ...]:
    specs = [
        ParamSpec(
            SYSID_MYGCS, ParamType.INT16, 255, 1, 255, "", "system id allowed to override RC"
        ),
        ParamSpec(
            RC_OVERRIDE_TIME,
            ParamType.REAL32,
            3.0,
            -1.0,
            120.0,
            "s",
            "RC override timeout; 0 disables overrides, negative never times out",
        ),
        ParamSpec(
            LIM_ROLL_CD,
            ParamType.INT16,
            4500,
            0,
            9000,
            "cdeg",
            "bank limit (FBWA demand at full stick)",
        ),
        ParamSpec(
            RCMAP_ROLL, ParamType.INT8, 1, 1, RC_PARAM_CHANNELS, "", "RC input channel for roll"
        ),
        ParamSpec(
            RCMAP_PITCH, ParamType.INT8, 2, 1, RC_PARAM_CHANNELS, "", "RC input channel for pitch"
        ),
        ParamSpec(
            RCMAP_THROTTLE,
            ParamType.INT8,
            3,
            1,
            RC_PARAM_CHANNELS,
            "",
            "RC input channel for throttle",
        ),
        ParamSpec(
            RCMAP_YAW, ParamType.INT8, 4, 1, RC_PARAM_CHANNELS, "", "RC input channel for yaw"
        ),
    ]
    for ch in range(1, RC_PARAM_CHANNELS + 1):
        specs += [
            ParamSpec(
                rc_param(ch, "MIN"), ParamType.INT16, 1100, 800, 2200, "PWM", f"RC{ch} minimum"
            ),
            ParamSpec(
                rc_param(ch, "TRIM"), ParamType.INT16, 1500, 800, 2200, "PWM", f"RC{ch} trim"
            ),
            ParamSpec(
                rc_param(ch, "MAX"), ParamType.INT16, 1900, 800, 2200, "PWM", f"RC{ch} maximum"
            ),
            ParamSpec(rc_param(ch, "REVERSED"), ParamType.INT8, 0, 0, 1, "", f"RC{ch} reversed"),
        ]
    for ch in range(1, SERVO_PARAM_CHANNELS + 1):
        specs += [
            ParamSpec(
                servo_param(ch, "MIN"),
                ParamType.INT16,
                1100,
                500,
                2200,
                "PWM",
                f"SERVO{ch} minimum",
            ),
            ParamSpec(
                servo_param(ch, "TRIM"), ParamType.INT16, 1500, 500, 2200, "PWM", f"SERVO{ch} trim"
            ),
            ParamSpec(
                servo_param(ch, "MAX"),
                ParamType.INT16,
                1900,
                500,
                2200,
                "PWM",
                f"SERVO{ch} maximum",
            ),
            ParamSpec(
                servo_param(ch, "REVERSED"), ParamType.INT8, 0, 0, 1, "", f"SERVO{ch} reversed"
            ),
        ]
    return tuple(specs)


PARAMS: tuple[ParamSpec, ...] = _build_table()
PARAM_BY_NAME: dict[str, ParamSpec] = {p.name: p for p in PARAMS}


def param_id_str(param_id: str | bytes | bytearray) -> str:
    """The parameter name in a ``param_id`` field: decoded, cut at the first NUL, at most 16 chars."""
    if isinstance(param_id, (bytes, bytearray)):
        param_id = bytes(param_id).decode("ascii", errors="replace")
    return param_id.split("\x00", 1)[0][:PARAM_ID_LEN]


def param_id_bytes(name: str) -> bytes:
    """``name`` as the bytes of a ``param_id`` field (pymavlink pads to 16 with NUL)."""
    raw = name.encode("ascii")
    if len(raw) > PARAM_ID_LEN:
        raise ConfigError(name, f"parameter names are at most {PARAM_ID_LEN} characters")
    return raw


def coerce_value(spec: ParamSpec, value: float) -> float:
    """``value`` as ``spec`` stores it (integers rounded), or raise :class:`ConfigError`.

    Raises
    ------
    ConfigError
        If ``value`` is not finite or lies outside ``[spec.minimum, spec.maximum]``.
    """
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(spec.name, f"value {value!r} is not finite")
    if spec.type.is_integer:
        v = float(round(v))
    if not (spec.minimum <= v <= spec.maximum):
        raise ConfigError(spec.name, f"value {v:g} outside [{spec.minimum:g}, {spec.maximum:g}]")
    return v
