"""The RC receiver and ArduPlane's RC and GCS failsafe chain, sans-I/O (simulated time in, events out).

Followed from ArduPlane (``radio.cpp``: ``read_radio``, ``control_failsafe``, ``rc_failsafe_active``;
``system.cpp``: ``check_short_failsafe``, ``check_long_failsafe``; ``events.cpp``), run at 50 Hz of
simulated time as Plane runs ``read_radio``:

- RC input is *valid* on a tick when the receiver delivered a frame or a new override arrived
  (``RC_Channels::read_input``), and the throttle channel then reads above ``THR_FS_VALUE``
  (``rc_throttle_value_ok``; always true with ``THR_FAILSAFE`` = 0). The throttle channel reads its
  override while one is in force (and ``RC_OPTIONS`` bit 1 does not ignore overrides), else the
  receiver, else 0: so without a receiver a companion that overrides only the roll channel does
  not keep RC failsafe away, as on a real Plane.
- RC failsafe is *active* when throttle is not valid or no valid input came for 1 s; after 10
  active ticks (0.2 s) ``rc_failsafe`` is set ("Throttle failsafe on"), and cleared again after 3
  good ticks. While active the roll, pitch and yaw inputs read trim: overrides do nothing.
- Short failsafe (``FS_SHORT_ACTN``, off with 3): 4.6 enters it as soon as ``rc_failsafe`` is set;
  4.7 (ArduPilot PR 30350) waits until the input has been invalid for ``FS_SHORT_TIMEOUT``. From
  MANUAL/FBWA/FBWB it switches to CIRCLE (action 0 or 1), FBWA (2) or FBWB (4) and returns to the
  mode it left when RC comes back.
- Long failsafe after ``FS_LONG_TIMEOUT`` (4.6: counted from the start of the short failsafe, 4.7:
  from the last valid input): clears every RC override and switches to RTL (``FS_LONG_ACTN`` 1;
  0 CONTINUE also means RTL from MANUAL/FBWA in ArduPlane; 2 GLIDE and 4 AUTO are not flown here,
  so they fall back to RTL too). It does not restore the mode when it clears.
- GCS failsafe (``FS_GCS_ENABL`` 1 or 2): when the ground station was seen once and then not for
  ``FS_LONG_TIMEOUT``, the same long event (overrides cleared, RTL). A ground station is *seen* on a
  HEARTBEAT, RC_CHANNELS_OVERRIDE or MANUAL_CONTROL from a GCS system id (so a companion that sends
  them as that id hides a lost ground station). It clears once the GCS is seen again within
  ``FS_SHORT_TIMEOUT``.

Times are integers in [us] of simulated time. The class holds state and returns what happened;
:class:`~plantsim.autopilot.Autopilot` changes the mode and sends the STATUSTEXTs.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

from protocol.ids import PlaneMode
from protocol.params import (
    FS_GCS_ENABL,
    FS_LONG_ACTN,
    FS_LONG_TIMEOUT,
    FS_SHORT_ACTN,
    FS_SHORT_TIMEOUT,
    THR_FAILSAFE,
    THR_FS_VALUE,
    Firmware,
    FsLongAction,
    FsShortAction,
    GcsFailsafe,
)

__all__ = [
    "FailsafeState",
    "FailsafeEvent",
    "ReceiverWindow",
    "StickChange",
    "RadioFailsafe",
    "RADIO_TICK_US",
    "RC_LOST_AFTER_US",
    "short_action_mode",
    "long_action_mode",
]

RADIO_TICK_US = 20_000  # read_radio at 50 Hz
RC_LOST_AFTER_US = 1_000_000  # rc_failsafe_active: no valid frame for 1 s
_COUNTER_ON = 10  # control_failsafe: ticks of active failsafe before rc_failsafe is set
_COUNTER_OFF_CAP = 3
_THR_FAILSAFE_ENABLED = 1

#: Modes a short failsafe acts from (rc_failsafe_short_on_event's first group).
_SHORT_FROM = (
    PlaneMode.MANUAL,
    PlaneMode.STABILIZE,
    PlaneMode.ACRO,
    PlaneMode.FBWA,
    PlaneMode.AUTOTUNE,
    PlaneMode.FBWB,
    PlaneMode.CRUISE,
    PlaneMode.TRAINING,
)
_LONG_FROM = _SHORT_FROM + (PlaneMode.CIRCLE, PlaneMode.LOITER, PlaneMode.TAKEOFF)


class FailsafeState(IntEnum):
    """``failsafe.state`` of ArduPlane."""

    NONE = 0
    SHORT = 1
    LONG = 2
    GCS = 3


# what every 50 Hz tick compares with, looked up once here rather than on the enum classes each time
_NONE, _SHORT = FailsafeState.NONE, FailsafeState.SHORT
_LONG, _GCS = FailsafeState.LONG, FailsafeState.GCS
_LONG_OR_GCS = (_LONG, _GCS)
_SHORT_DISABLED = FsShortAction.DISABLED
_GCS_HEARTBEAT_ACTIONS = (GcsFailsafe.HEARTBEAT, GcsFailsafe.HB_RSSI)


@dataclass(frozen=True)
class FailsafeEvent:
    """Something the failsafe chain did at ``time_us``: a text to send and maybe a mode to enter.

    ``kind`` is one of ``throttle_on``, ``throttle_off``, ``short_on``, ``short_off``, ``long_on``,
    ``long_off``, ``gcs_on``, ``gcs_off``. ``mode`` is the mode to switch to (None: no change);
    ``restore`` asks to go back to the mode saved at the short failsafe, if the current mode is
    still the failsafe's; ``clear_overrides`` drops every RC override.
    """

    kind: str
    time_us: int
    text: str
    mode: PlaneMode | None = None
    restore: bool = False
    clear_overrides: bool = False


@dataclass(frozen=True)
class ReceiverWindow:
    """Simulated time [s] during which a source is lost: ``[start_s, end_s)``, end None = for good."""

    start_s: float
    end_s: float | None = None

    def covers(self, time_us: int) -> bool:
        t = time_us * 1e-6
        return t >= self.start_s and (self.end_s is None or t < self.end_s)


@dataclass(frozen=True)
class StickChange:
    """From simulated time ``time_s`` [s] on, the receiver's ``channel`` reads ``pwm`` [us]
    (``plantsim --rc-channel N=PWM@T``: a pilot moving a switch or stick)."""

    channel: int
    pwm: int
    time_s: float


def short_action_mode(action: int, current: PlaneMode) -> PlaneMode | None:
    """The mode FS_SHORT_ACTN ``action`` switches to from ``current`` (None: stay)."""
    if current not in _SHORT_FROM:
        return None
    if action == FsShortAction.FBWA:
        return PlaneMode.FBWA
    if action == FsShortAction.FBWB:
        return PlaneMode.FBWB
    return PlaneMode.CIRCLE


def long_action_mode(action: int, current: PlaneMode) -> PlaneMode | None:
    """The mode FS_LONG_ACTN ``action`` switches to from ``current`` (None: stay).

    From the manual and stabilised modes and CIRCLE ArduPlane goes to RTL for CONTINUE and RTL, to
    GLIDE or AUTO for those actions and only releases the parachute for PARACHUTE; this plant flies
    neither GLIDE nor AUTO, so those become RTL. From RTL it stays.
    """
    if current not in _LONG_FROM or action == FsLongAction.PARACHUTE:
        return None
    return PlaneMode.RTL


class RadioFailsafe:
    """RC receiver, RC (throttle) failsafe and GCS failsafe of one vehicle.

    Parameters
    ----------
    firmware
        4.6 or 4.7 rules for the short/long timing.
    receiver
        The vehicle has an RC receiver (sticks centred: every channel at its trim).
    receiver_lost
        Windows of simulated time in which the receiver delivers nothing.
    gcs
        A ground station (simulated inside the plant) is seen every tick.
    gcs_lost
        Windows in which that ground station is silent.
    """

    def __init__(
        self,
        firmware: Firmware | str,
        *,
        receiver: bool = True,
        receiver_lost: tuple[ReceiverWindow, ...] = (),
        gcs: bool = True,
        gcs_lost: tuple[ReceiverWindow, ...] = (),
    ) -> None:
        self.firmware = Firmware(firmware)
        self.receiver = receiver
        self.receiver_lost = receiver_lost
        self.gcs = gcs
        self.gcs_lost = gcs_lost
        self.state = FailsafeState.NONE
        self.rc_failsafe = False
        self.active = False  # rc_failsafe_active() at the last tick
        self.throttle_counter = 0
        self.last_valid_rc_us = 0
        self.short_timer_us = 0
        self.saved_mode: PlaneMode | None = None
        self.mode_by_failsafe = False  # the current mode was set by a radio failsafe
        self.gcs_last_seen_us: int | None = None
        self.next_tick_us = 0
        self._new_override = False
        self.events: list[FailsafeEvent] = []

    # ------------------------------------------------------------------------- inputs ----------
    def receiver_delivers(self, time_us: int) -> bool:
        """The receiver has a frame at ``time_us``."""
        lost = self.receiver_lost
        return self.receiver and not (lost and any(w.covers(time_us) for w in lost))

    def note_override(self) -> None:
        """A new RC override (RC_CHANNELS_OVERRIDE or MANUAL_CONTROL) was stored."""
        self._new_override = True

    def gcs_seen(self, time_us: int) -> None:
        """A message that counts as the ground station's (HEARTBEAT, override) arrived."""
        self.gcs_last_seen_us = time_us

    # -------------------------------------------------------------------------- ticks ----------
    def tick(
        self,
        time_us: int,
        mode: PlaneMode,
        throttle_pwm: int,
        throttle_reversed: bool,
        overrides_used: bool,
        params: _Params,
    ) -> list[FailsafeEvent]:
        """One 50 Hz ``read_radio`` + failsafe check at ``time_us``; return what happened.

        Parameters
        ----------
        throttle_pwm
            What the throttle channel reads now (override, receiver, or 0).
        overrides_used
            Overrides count as input (RC_OPTIONS bit 1 clear and one is in force).
        params
            The vehicle's parameters (``get``).
        """
        out: list[FailsafeEvent] = []
        self.next_tick_us = time_us + RADIO_TICK_US
        lost = self.gcs_lost
        if self.gcs and not (lost and any(w.covers(time_us) for w in lost)):
            self.gcs_last_seen_us = time_us
        new_input = self.receiver_delivers(time_us) or (self._new_override and overrides_used)
        self._new_override = False
        thr_fs = int(params.get(THR_FAILSAFE))
        if thr_fs == 0:
            throttle_ok = True
        elif throttle_reversed:
            throttle_ok = throttle_pwm < params.get(THR_FS_VALUE)
        else:
            throttle_ok = throttle_pwm > params.get(THR_FS_VALUE)
        if new_input and throttle_ok:
            self.last_valid_rc_us = time_us
        self.active = (not throttle_ok) or (time_us - self.last_valid_rc_us > RC_LOST_AFTER_US)
        if thr_fs == _THR_FAILSAFE_ENABLED:
            if self.active:
                self.throttle_counter = min(_COUNTER_ON, self.throttle_counter + 1)
                if self.throttle_counter == _COUNTER_ON and not self.rc_failsafe:
                    self.rc_failsafe = True
                    out.append(FailsafeEvent("throttle_on", time_us, "Throttle failsafe on"))
            elif self.throttle_counter > 0:
                self.throttle_counter = min(_COUNTER_OFF_CAP, self.throttle_counter - 1)
                if self.throttle_counter == 1:
                    out.append(FailsafeEvent("throttle_off", time_us, "Throttle failsafe off"))
                elif self.throttle_counter == 0:
                    self.rc_failsafe = False
        out += self._check_short(time_us, mode, params)
        out += self._check_long(time_us, mode, params)
        self.events += out
        return out

    def _check_short(self, t: int, mode: PlaneMode, params: _Params) -> list[FailsafeEvent]:
        action = int(params.get(FS_SHORT_ACTN))
        out: list[FailsafeEvent] = []
        if action != _SHORT_DISABLED and self.state == _NONE:
            due = self.rc_failsafe
            if due and self.firmware is not Firmware.V4_6:
                due = t - self.last_valid_rc_us > params.get(FS_SHORT_TIMEOUT) * 1e6
            if due:
                self.state = _SHORT
                self.short_timer_us = t
                self.saved_mode = mode
                new = short_action_mode(action, mode)
                if new is not None and new != mode:
                    self.mode_by_failsafe = True
                    text = f"RC Short Failsafe: switched to {new.name}"
                else:
                    text = "RC Short Failsafe On"
                out.append(FailsafeEvent("short_on", t, text, mode=new))
        if self.state == _SHORT and (not self.rc_failsafe or action == _SHORT_DISABLED):
            self.state = _NONE
            restore = self.mode_by_failsafe
            self.mode_by_failsafe = False
            out.append(
                FailsafeEvent(
                    "short_off",
                    t,
                    "RC Short Failsafe Cleared",
                    mode=self.saved_mode if restore else None,
                    restore=restore,
                )
            )
        return out

    def _check_long(self, t: int, mode: PlaneMode, params: _Params) -> list[FailsafeEvent]:
        long_s = params.get(FS_LONG_TIMEOUT)
        gcs_fs = int(params.get(FS_GCS_ENABL))
        gcs_age = None if self.gcs_last_seen_us is None else t - self.gcs_last_seen_us
        out: list[FailsafeEvent] = []
        if self.state not in _LONG_OR_GCS:
            since = self.last_valid_rc_us
            if self.firmware is Firmware.V4_6 and self.state == _SHORT:
                since = self.short_timer_us
            kind = None
            if self.rc_failsafe and t - since > long_s * 1e6:
                kind, state, who = "long_on", _LONG, "RC Long"
            elif (
                gcs_fs in _GCS_HEARTBEAT_ACTIONS
                and gcs_age is not None
                and gcs_age > long_s * 1e6
            ):
                kind, state, who = "gcs_on", _GCS, "GCS"
            if kind is not None:
                self.state = state
                new = long_action_mode(int(params.get(FS_LONG_ACTN)), mode)
                self.mode_by_failsafe = False
                name = (new or mode).name
                out.append(
                    FailsafeEvent(
                        kind,
                        t,
                        f"{who} Failsafe On: switched to {name}",
                        mode=new,
                        clear_overrides=True,
                    )
                )
        else:
            clear_s = (
                params.get(FS_SHORT_TIMEOUT)
                if int(params.get(FS_SHORT_ACTN)) != _SHORT_DISABLED
                else long_s
            )
            if self.state == _GCS and gcs_age is not None and gcs_age < clear_s * 1e6:
                self.state = _NONE
                out.append(FailsafeEvent("gcs_off", t, "GCS Failsafe Cleared"))
            elif self.state == _LONG and not self.rc_failsafe:
                self.state = _NONE
                out.append(FailsafeEvent("long_off", t, "RC Long Failsafe Cleared"))
        return out


class _Params(Protocol):  # the part of ParameterStore used here (typing only)
    def get(self, name: str) -> float: ...
