"""How the aileron command reaches the autopilot: RC_CHANNELS_OVERRIDE or MANUAL_CONTROL, and its release.

Sans-I/O: a PWM goes in, the message to send comes out.

- ``rc-override``: RC_CHANNELS_OVERRIDE with the PWM on RCMAP_ROLL and 65535 ("leave as it is") on
  every other channel; release is 0 on channels 1-8, 65534 on 9-18.
- ``manual-control``: MANUAL_CONTROL addressed to the autopilot (``target`` must be its id: ArduPilot
  ignores 0). ArduPlane (``handle_manual_control_axes``) maps y onto the roll channel as
  ``RCn_MIN + (RCn_MAX - RCn_MIN) (y + 1000) / 2000``, truncated to an integer, through the same
  override path (same ground station id rule, RC_OPTIONS, RC_OVERRIDE_TIME). That mapping is linear
  between MIN and MAX and ignores TRIM and REVERSED, so y is computed from the PWM the RC mapping
  gives (trim and reversal included) by inverting it exactly: the smallest y whose truncated PWM is
  the wanted one. x (pitch), z (throttle) and r (rudder) are sent as INT16_MAX, which ArduPilot
  reads as "no override" for that axis, so pitch, throttle and rudder stay with the pilot's
  receiver (and RC failsafe stays the receiver's business). Release is y = INT16_MAX.
"""

from __future__ import annotations

from companion.config import OutputKind
from protocol import ids
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.pwm import RcChannelMap

__all__ = ["INT16_MAX", "manual_control_y", "command_message", "release_message"]

INT16_MAX = 32767  # MANUAL_CONTROL: "this axis is not given"
_Y_RANGE = 1000


def manual_control_y(pwm: int, rc_map: RcChannelMap) -> int:
    """The MANUAL_CONTROL y in -1000..1000 that ArduPlane turns into ``pwm`` [us] on the roll channel.

    Exact for integer PWM between RCn_MIN and RCn_MAX when MAX - MIN <= 2000 (each step of y moves the
    PWM by less than 1 us): the smallest ``y`` with ``MIN + (MAX - MIN)(y + 1000)/2000 >= pwm``, whose
    truncation is ``pwm``. Clipped to -1000..1000 outside MIN..MAX.
    """
    lo, hi = rc_map.min_pwm, rc_map.max_pwm
    span = hi - lo
    k = -(-(int(pwm) - lo) * 2 * _Y_RANGE // span)  # ceil, in integers
    return max(-_Y_RANGE, min(_Y_RANGE, k - _Y_RANGE))


def command_message(
    output: OutputKind, target_system: int, target_component: int, roll_channel: int, rc_map: RcChannelMap, pwm: int
) -> MAVLinkMessage:
    """The message that puts ``pwm`` [us] on the roll channel, for ``output``."""
    if output is OutputKind.MANUAL_CONTROL:
        return dialect.MAVLink_manual_control_message(
            target_system, INT16_MAX, manual_control_y(pwm, rc_map), INT16_MAX, INT16_MAX, 0
        )
    return _override(target_system, target_component, roll_channel, pwm)


def release_message(output: OutputKind, target_system: int, target_component: int, roll_channel: int) -> MAVLinkMessage:
    """The message that gives the roll channel back to the radio, for ``output``."""
    if output is OutputKind.MANUAL_CONTROL:
        return dialect.MAVLink_manual_control_message(target_system, INT16_MAX, INT16_MAX, INT16_MAX, INT16_MAX, 0)
    value = ids.RC_RELEASE if roll_channel <= ids.RC_CHANNELS_LOW else ids.RC_RELEASE_HIGH
    return _override(target_system, target_component, roll_channel, value)


def _override(target_system: int, target_component: int, roll_channel: int, value: int) -> MAVLinkMessage:
    chans = [ids.RC_IGNORE] * ids.RC_CHANNELS_ALL
    chans[roll_channel - 1] = value
    return dialect.MAVLink_rc_channels_override_message(target_system, target_component, *chans)
