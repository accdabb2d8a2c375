"""Well-known MAVLink numbers: system/component ids, ArduPlane modes, RC override sentinels."""

from enum import IntEnum

from protocol.mavlink import dialect

__all__ = [
    "AUTOPILOT_SYSID",
    "AUTOPILOT_COMPID",
    "GCS_SYSID",
    "COMPANION_COMPID",
    "PlaneMode",
    "RC_RELEASE",
    "RC_IGNORE",
    "RC_RELEASE_HIGH",
    "RC_CHANNELS_LOW",
    "RC_CHANNELS_ALL",
    "MAV_CMD_SET_MESSAGE_INTERVAL",
    "MAV_CMD_DO_SET_MODE",
    "MAV_CMD_REQUEST_MESSAGE",
    "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED",
    "MESSAGE_ID",
]

AUTOPILOT_SYSID = 1
AUTOPILOT_COMPID = dialect.MAV_COMP_ID_AUTOPILOT1  # 1
GCS_SYSID = 255  # ArduPilot's SYSID_MYGCS default
COMPANION_COMPID = dialect.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

# RC_CHANNELS_OVERRIDE sentinels (MAVLink common.xml, as ArduPilot interprets them)
RC_RELEASE = 0  # channels 1-8: give the channel back to the radio
RC_IGNORE = 65535  # UINT16_MAX: leave this channel as it is
RC_RELEASE_HIGH = 65534  # channels 9-18: release (0 and 65535 mean ignore there)
RC_CHANNELS_LOW = 8
RC_CHANNELS_ALL = 18

MAV_CMD_SET_MESSAGE_INTERVAL = dialect.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
MAV_CMD_DO_SET_MODE = dialect.MAV_CMD_DO_SET_MODE  # 176
MAV_CMD_REQUEST_MESSAGE = dialect.MAV_CMD_REQUEST_MESSAGE  # 512
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = dialect.MAV_MODE_FLAG_SAFETY_ARMED


class PlaneMode(IntEnum):
    """ArduPlane flight-mode numbers (HEARTBEAT.custom_mode)."""

    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    TRAINING = 3
    ACRO = 4
    FBWA = 5
    FBWB = 6
    CRUISE = 7
    AUTOTUNE = 8
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


MESSAGE_ID = {
    name[len("MAVLINK_MSG_ID_") :]: value
    for name, value in vars(dialect).items()
    if name.startswith("MAVLINK_MSG_ID_")
}
