"""ArduPilot parameter names, types, defaults and ranges that the plant serves and the companion reads.

Values travel in ``PARAM_VALUE.param_value`` (a float) with ``param_type`` set, using ArduPilot's
"cast" encoding: an integer parameter is sent as the float equal to its value (not its bytes). The
table order here is the parameter index order the plant uses for ``PARAM_REQUEST_READ`` by index
and for ``PARAM_REQUEST_LIST``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum

from protocol.errors import ConfigError
from protocol.mavlink import dialect

__all__ = [
    "Firmware",
    "DEFAULT_FIRMWARE",
    "param_table",
    "param_specs",
    "gcs_sysid_params",
    "MAV_GCS_SYSID",
    "MAV_GCS_SYSID_HI",
    "MAV_SYSID",
    "SYSID_THISMAV",
    "RC_OPTIONS",
    "RC_OPTION_IGNORE_RECEIVER",
    "RC_OPTION_IGNORE_OVERRIDES",
    "RC_OPTION_IGNORE_FAILSAFE",
    "FS_SHORT_ACTN",
    "FS_SHORT_TIMEOUT",
    "FS_LONG_ACTN",
    "FS_LONG_TIMEOUT",
    "FS_GCS_ENABL",
    "THR_FAILSAFE",
    "THR_FS_VALUE",
    "FsShortAction",
    "FsLongAction",
    "GcsFailsafe",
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

# ArduPilot 4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID and SYSID_THISMAV to MAV_SYSID, and added
# MAV_GCS_SYSID_HI: with HI > MAV_GCS_SYSID every id in [MAV_GCS_SYSID, HI] is a ground station
# (GCS::sysid_is_gcs), otherwise only MAV_GCS_SYSID is.
MAV_GCS_SYSID = "MAV_GCS_SYSID"
MAV_GCS_SYSID_HI = "MAV_GCS_SYSID_HI"
MAV_SYSID = "MAV_SYSID"
SYSID_THISMAV = "SYSID_THISMAV"
RC_OPTIONS = "RC_OPTIONS"
FS_SHORT_ACTN = "FS_SHORT_ACTN"
FS_SHORT_TIMEOUT = "FS_SHORT_TIMEOUT"
FS_LONG_ACTN = "FS_LONG_ACTN"
FS_LONG_TIMEOUT = "FS_LONG_TIMEOUT"
FS_GCS_ENABL = "FS_GCS_ENABL"
THR_FAILSAFE = "THR_FAILSAFE"
THR_FS_VALUE = "THR_FS_VALUE"

# RC_OPTIONS bits (RC_Channels::Option)
RC_OPTION_IGNORE_RECEIVER = 1 << 0
RC_OPTION_IGNORE_OVERRIDES = 1 << 1
RC_OPTION_IGNORE_FAILSAFE = 1 << 2


class Firmware(str, Enum):
    """ArduPilot Plane versions whose parameter names and rules the plant presents (``--firmware``)."""

    V4_6 = "4.6"
    V4_7 = "4.7"


DEFAULT_FIRMWARE = Firmware.V4_7


class FsShortAction(IntEnum):
    """FS_SHORT_ACTN (ArduPlane ``failsafe_action_short``)."""

    BESTGUESS = 0  # CIRCLE, or no change in AUTO/GUIDED/LOITER
    CIRCLE = 1
    FBWA = 2
    DISABLED = 3
    FBWB = 4


class FsLongAction(IntEnum):
    """FS_LONG_ACTN (ArduPlane ``failsafe_action_long``)."""

    CONTINUE = 0
    RTL = 1
    GLIDE = 2
    PARACHUTE = 3
    AUTO = 4


class GcsFailsafe(IntEnum):
    """FS_GCS_ENABL (ArduPlane ``gcs_failsafe``)."""

    OFF = 0
    HEARTBEAT = 1
    HB_RSSI = 2
    HB_AUTO = 3


class ParamType(IntEnum):
    """``MAV_PARAM_TYPE`` values used by ArduPilot parameters."""

    INT8 = dialect.MAV_PARAM_TYPE_INT8
    INT16 = dialect.MAV_PARAM_TYPE_INT16
    INT32 = dialect.MAV_PARAM_TYPE_INT32
    REAL32 = dialect.MAV_PARAM_TYPE_REAL32

    @property
    def integral(self) -> bool:
        """An integer type (``is_integer`` would shadow ``int.is_integer``, a method from Python 3.12)."""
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


def _identity_specs(firmware: Firmware) -> list[ParamSpec]:
    if firmware is Firmware.V4_6:
        return [
            ParamSpec(SYSID_THISMAV, ParamType.INT16, 1, 1, 255, "", "our MAVLink system id"),
            ParamSpec(
                SYSID_MYGCS, ParamType.INT16, 255, 1, 255, "", "ground station system id"
            ),
        ]
    return [
        ParamSpec(MAV_SYSID, ParamType.INT16, 1, 1, 255, "", "our MAVLink system id"),
        ParamSpec(MAV_GCS_SYSID, ParamType.INT16, 255, 1, 255, "", "ground station system id"),
        ParamSpec(
            MAV_GCS_SYSID_HI,
            ParamType.INT16,
            0,
            0,
            255,
            "",
            "top of the ground station id range (ignored unless above MAV_GCS_SYSID)",
        ),
    ]


def _failsafe_specs() -> list[ParamSpec]:
    return [
        ParamSpec(
            RC_OPTIONS,
            ParamType.INT32,
            0,
            0,
            2**31 - 1,
            "",
            "RC options bitmask (bit 1: ignore MAVLink overrides)",
        ),
        ParamSpec(
            FS_SHORT_ACTN, ParamType.INT8, 0, 0, 4, "", "short failsafe action (0 CIRCLE, 3 off)"
        ),
        ParamSpec(
            FS_SHORT_TIMEOUT, ParamType.REAL32, 1.5, 1.0, 100.0, "s", "short failsafe timeout"
        ),
        ParamSpec(FS_LONG_ACTN, ParamType.INT8, 0, 0, 4, "", "long failsafe action (1 RTL)"),
        ParamSpec(
            FS_LONG_TIMEOUT, ParamType.REAL32, 5.0, 1.0, 300.0, "s", "long failsafe timeout"
        ),
        ParamSpec(
            FS_GCS_ENABL, ParamType.INT8, 0, 0, 3, "", "GCS failsafe (1: heartbeat lost)"
        ),
        ParamSpec(THR_FAILSAFE, ParamType.INT8, 1, 0, 2, "", "throttle/RC failsafe enable"),
        ParamSpec(
            THR_FS_VALUE, ParamType.INT16, 950, 925, 2200, "PWM", "throttle failsafe threshold"
        ),
    ]


def _build_table(firmware: Firmware = DEFAULT_FIRMWARE) -> tuple[ParamSpec, ...]:
    specs = _identity_specs(Firmware(firmware)) + _failsafe_specs() + [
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


_TABLES: dict[Firmware, tuple[ParamSpec, ...]] = {f: _build_table(f) for f in Firmware}
_BY_NAME: dict[Firmware, dict[str, ParamSpec]] = {
    f: {p.name: p for p in t} for f, t in _TABLES.items()
}


def param_table(firmware: Firmware | str = DEFAULT_FIRMWARE) -> tuple[ParamSpec, ...]:
    """The parameters a plant presenting ``firmware`` serves, in index order."""
    return _TABLES[Firmware(firmware)]


def param_specs(firmware: Firmware | str = DEFAULT_FIRMWARE) -> dict[str, ParamSpec]:
    """``name -> ParamSpec`` of :func:`param_table`."""
    return _BY_NAME[Firmware(firmware)]


def gcs_sysid_params(firmware: Firmware | str) -> tuple[str, str | None]:
    """(ground station id parameter, top-of-range parameter or None) of ``firmware``."""
    if Firmware(firmware) is Firmware.V4_6:
        return SYSID_MYGCS, None
    return MAV_GCS_SYSID, MAV_GCS_SYSID_HI


#: The default firmware's table (4.7) and its index by name.
PARAMS: tuple[ParamSpec, ...] = param_table(DEFAULT_FIRMWARE)
PARAM_BY_NAME: dict[str, ParamSpec] = param_specs(DEFAULT_FIRMWARE)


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
    if spec.type.integral:
        v = float(round(v))
    if not (spec.minimum <= v <= spec.maximum):
        raise ConfigError(spec.name, f"value {v:g} outside [{spec.minimum:g}, {spec.maximum:g}]")
    return v
