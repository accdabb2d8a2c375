"""An ArduPilot Plane on the wire, sans-I/O: MAVLink messages and times in, MAVLink messages out.

:class:`Autopilot` owns a :class:`~plantsim.plant.Plant` and everything a ground station or
companion sees of the vehicle: parameters, flight mode, arming, RC overrides, commands and the
periodic telemetry. It never reads a clock: simulated time advances only through
:meth:`Autopilot.advance_to`, and wall-clock time (HEARTBEAT, SYSTEM_TIME, STATUSTEXT rate limits)
arrives as an argument. The pacers in :mod:`plantsim.pacing` decide when time advances.

ArduPilot semantics followed (``GCS_Common.cpp``, ``MAVLink_routing.cpp``, ``RC_Channel.cpp``):

- a message with a ``target_system`` is processed only if it is 0 (broadcast) or ours, and then only
  if its ``target_component`` (when present) is 0 or ours;
- the ground station is the system SYSID_MYGCS (4.6), or any system in MAV_GCS_SYSID..MAV_GCS_SYSID_HI
  when HI is above MAV_GCS_SYSID, else MAV_GCS_SYSID alone (4.7, ``GCS::sysid_is_gcs``);
- RC_CHANNELS_OVERRIDE only from the ground station (:mod:`plantsim.rc` for the channel rules);
  RC_OPTIONS bit 1 stores overrides but ignores them; override age is measured in simulated time,
  which in realtime runs with the wall clock;
- MANUAL_CONTROL only from the ground station and addressed to our system id (``target`` 0 is not
  ours): y onto the roll channel, x (reversed) pitch, z throttle, r rudder, through the same override
  path (``manual_override``: RCn_MIN + (RCn_MAX - RCn_MIN) (v + 1000) / 2000, INT16_MAX releases);
- HEARTBEAT, RC_CHANNELS_OVERRIDE and MANUAL_CONTROL from the ground station count as seeing it
  (GCS failsafe), and the RC and GCS failsafe chain of :mod:`plantsim.failsafe` runs at 50 Hz;
- a mode change (commanded or by a failsafe) sends a HEARTBEAT at once, as ``Plane::set_mode`` does,
  and so does the first message from a system/component not heard before;
- MAV_CMD_DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1 (else DENIED), a mode the
  plant does not fly is FAILED; SET_MODE is answered with a COMMAND_ACK whose command is 11, the
  SET_MODE message id, as ArduPilot does;
- MAV_CMD_SET_MESSAGE_INTERVAL for a message the plant does not stream is DENIED; unknown commands
  are UNSUPPORTED;
- PARAM_REQUEST_READ uses ``param_index`` unless it is -1, then ``param_id``; unknown parameters get
  no reply. A PARAM_SET the plant refuses (unknown, out of range, not finite, or breaking
  MIN < TRIM < MAX) is answered with the current value and a STATUSTEXT.

Surfaces: in MANUAL, aileron command = normalised roll input * 21.5 deg and rudder command =
normalised yaw input * 30 deg (``RCMAP_ROLL``/``RCMAP_YAW`` pick the input channels, ``RCn_*`` their
calibration); in FBWA and FBWB the roll input is a bank demand of ``stick * LIM_ROLL_CD / 100`` deg
flown by :class:`~plantsim.rollloop.RollLoop` at 50 Hz of simulated time; CIRCLE and RTL (the
failsafe modes) fly a constant bank of ``LIM_ROLL_CD / 3`` to the right, as ArduPlane's CIRCLE does
without a position fix (the plant has none), and ignore the sticks. While RC failsafe is active every
stick reads trim. SERVO_OUTPUT_RAW reports the
surfaces' actual positions through ``SERVOn_*`` (servo1 aileron, servo2 elevator, servo3 throttle,
servo4 rudder; elevator and throttle pass their inputs straight through).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from plantsim.actuator import RUDDER
from plantsim.dynamics import Observation, SimulationConfig
from plantsim.errors import PlantError
from plantsim.failsafe import (
    FailsafeEvent,
    FailsafeState,
    RadioFailsafe,
    ReceiverWindow,
    StickChange,
)
from plantsim.models import TRIM_PITCH_RAD
from plantsim.parameters import ParameterStore
from plantsim.plant import Plant, make_plant
from plantsim.rc import MANUAL_CONTROL_AXES, RcOverrides, manual_control_pwm, override_values
from plantsim.rollloop import RollLoop
from plantsim.streams import (
    DEFAULT_SIM_INTERVALS_US,
    DEFAULT_WALL_INTERVALS_US,
    DISABLED,
    StreamSchedule,
)
from protocol.codec import CodecCounters
from protocol.errors import ConfigError
from protocol.ids import (
    AUTOPILOT_COMPID,
    AUTOPILOT_SYSID,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    PlaneMode,
)
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import (
    DEFAULT_FIRMWARE,
    LIM_ROLL_CD,
    MAV_SYSID,
    PARAM_ID_LEN,
    RC_OPTION_IGNORE_OVERRIDES,
    RC_OPTION_IGNORE_RECEIVER,
    RC_OPTIONS,
    RC_OVERRIDE_TIME,
    RCMAP_PITCH,
    RCMAP_ROLL,
    RCMAP_THROTTLE,
    RCMAP_YAW,
    SYSID_THISMAV,
    Firmware,
    gcs_sysid_params,
    param_id_bytes,
    param_id_str,
)
from protocol.units import ms_from_s

__all__ = [
    "AutopilotConfig",
    "AutopilotCounters",
    "Autopilot",
    "HandleResult",
    "ModeError",
    "SUPPORTED_MODES",
    "MODE_TRANSITIONS",
]

ID_ATTITUDE = dialect.MAVLINK_MSG_ID_ATTITUDE
ID_HEARTBEAT = dialect.MAVLINK_MSG_ID_HEARTBEAT
ID_SERVO_OUTPUT_RAW = dialect.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW
ID_RC_CHANNELS = dialect.MAVLINK_MSG_ID_RC_CHANNELS
ID_SYS_STATUS = dialect.MAVLINK_MSG_ID_SYS_STATUS
ID_SYSTEM_TIME = dialect.MAVLINK_MSG_ID_SYSTEM_TIME
ID_SET_MODE = dialect.MAVLINK_MSG_ID_SET_MODE
ID_VFR_HUD = dialect.MAVLINK_MSG_ID_VFR_HUD
VFR_HUD_INTERVAL_US = 250_000
"""VFR_HUD's interval from a plant with an airspeed (a JSBSim aircraft): 4 Hz, ArduPilot's SR_EXTRA2 default."""
_KT_M_S = 0.514444
MAV_CMD_GET_MESSAGE_INTERVAL = dialect.MAV_CMD_GET_MESSAGE_INTERVAL
MAV_CMD_COMPONENT_ARM_DISARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM

ACCEPTED = dialect.MAV_RESULT_ACCEPTED
DENIED = dialect.MAV_RESULT_DENIED
FAILED = dialect.MAV_RESULT_FAILED
UNSUPPORTED = dialect.MAV_RESULT_UNSUPPORTED

SUPPORTED_MODES = (
    PlaneMode.MANUAL,
    PlaneMode.FBWA,
    PlaneMode.FBWB,
    PlaneMode.CIRCLE,
    PlaneMode.RTL,
)
#: Modes flown by the roll loop (all but MANUAL). Sets: a mode is looked up in them at every tick.
_LOOP_MODES = frozenset((PlaneMode.FBWA, PlaneMode.FBWB, PlaneMode.CIRCLE, PlaneMode.RTL))
#: Modes whose bank demand is the roll stick (the others fly LIM_ROLL_CD / 3).
_STICK_MODES = frozenset((PlaneMode.FBWA, PlaneMode.FBWB))


def _transitions() -> dict[tuple[PlaneMode, PlaneMode], str]:
    table: dict[tuple[PlaneMode, PlaneMode], str] = {}
    for a in SUPPORTED_MODES:
        for b in SUPPORTED_MODES:
            if a == b:
                table[(a, b)] = "stay"
            elif b == PlaneMode.MANUAL:
                table[(a, b)] = "hand the surfaces to the sticks"
            elif a == PlaneMode.MANUAL:
                table[(a, b)] = "engage roll loop (bumpless)"
            else:
                table[(a, b)] = "roll loop keeps running, new bank demand"
    return table


#: (from, to) -> what entering ``to`` does. A pair missing here is refused (:class:`ModeError`).
MODE_TRANSITIONS: dict[tuple[PlaneMode, PlaneMode], str] = _transitions()

_D = dialect
# SYS_STATUS as GCS::update_sensor_status_flags and GCS_Plane build it, for what this plant has:
# IMU, AHRS, motor outputs, battery (present, no monitor enabled), pre-arm checks, the RC receiver
# once input was seen, and Plane's control bits. Health also carries the bits ArduPilot sets for
# "not failed" things that are not present: logging and the geofence (MAVProxy reads a missing
# GEOFENCE health bit as a fence breach).
_PRESENT_ALWAYS = (
    _D.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | _D.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _D.MAV_SYS_STATUS_AHRS
    | _D.MAV_SYS_STATUS_SENSOR_BATTERY
    | _D.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _D.MAV_SYS_STATUS_PREARM_CHECK
    | _D.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | _D.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | _D.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | _D.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | _D.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
)
_ENABLED_ALWAYS = (
    _D.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | _D.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _D.MAV_SYS_STATUS_AHRS
    | _D.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _D.MAV_SYS_STATUS_PREARM_CHECK
)
_HEALTHY_ALWAYS = (
    _D.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | _D.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _D.MAV_SYS_STATUS_AHRS
    | _D.MAV_SYS_STATUS_SENSOR_BATTERY
    | _D.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _D.MAV_SYS_STATUS_LOGGING
    | _D.MAV_SYS_STATUS_GEOFENCE
)
_STABILIZING = (
    _D.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _D.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
)
_NAVIGATING = (
    _D.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | _D.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | _D.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
)
_RC_RECEIVER = _D.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
_U16 = 65535
_U32 = 2**32
_TEXT_LEN = 50  # STATUSTEXT.text
_REJECT_REPORT_S = 1.0  # at most one "bad frames" STATUSTEXT per second (wall clock)
_TEXT_BURST = 5  # other STATUSTEXTs: a bucket of 5, refilled at 5 per second
_TEXT_RATE_PER_S = 5.0
_NORMS_KEPT = 256  # PWM -> normalised input mappings kept per parameter revision


class ModeError(PlantError, ValueError):
    """A mode change the plant does not make (unsupported mode or missing transition)."""


@dataclass(frozen=True)
class AutopilotConfig:
    """How the autopilot behaves (everything else is parameters, changeable over MAVLink).

    Parameters
    ----------
    sim
        The simulation to fly.
    seed
        Seed of the simulation's noise and disturbance; None for an unpredictable one.
    system_id, component_id
        Our MAVLink ids.
    grid_us
        Simulated-time grid [us] on which the plant changes surface commands, runs its roll loop,
        times out overrides and sends telemetry: the internal step (1 ms) in realtime, the period in
        lockstep (so a lockstep period is one simulation step).
    lockstep
        ATTITUDE is sent once per step by the lockstep pacer instead of on its interval.
    loop_rate_hz
        Rate of the FBWA roll loop [Hz] (simulated time; rounded up onto the grid).
    initial_mode
        Mode at start (MANUAL, so a companion can fly at once).
    armed
        Armed at start.
    params
        ``(name, value)`` pairs to start from instead of the defaults.
    firmware
        The ArduPilot version whose parameter names and rules the plant presents.
    rc_receiver
        The vehicle has an RC receiver, sticks centred (False: ``--no-rc-receiver``).
    rc_lost
        Windows of simulated time in which the receiver delivers nothing.
    gcs
        A healthy ground station is simulated inside the plant (False: ``--no-gcs``, only
        messages from a GCS system id count).
    gcs_lost
        Windows in which the simulated ground station is silent.
    rc_schedule
        Receiver channel changes over simulated time (``--rc-channel N=PWM@T``); a channel reads
        its trim until its first change.
    """

    sim: SimulationConfig = field(default_factory=SimulationConfig)
    seed: int | None = None
    system_id: int = AUTOPILOT_SYSID
    component_id: int = AUTOPILOT_COMPID
    grid_us: int = 1000
    lockstep: bool = False
    loop_rate_hz: float = 50.0
    initial_mode: PlaneMode = PlaneMode.MANUAL
    armed: bool = True
    params: tuple[tuple[str, float], ...] = ()
    firmware: Firmware = DEFAULT_FIRMWARE
    rc_receiver: bool = True
    rc_lost: tuple[ReceiverWindow, ...] = ()
    gcs: bool = True
    gcs_lost: tuple[ReceiverWindow, ...] = ()
    rc_schedule: tuple[StickChange, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "firmware", Firmware(self.firmware))
        if not (isinstance(self.grid_us, int) and self.grid_us >= 1):
            raise ConfigError("grid_us", f"must be an integer >= 1 us, got {self.grid_us!r}")
        if not (0.1 <= self.loop_rate_hz <= 1000.0):
            raise ConfigError("loop_rate_hz", f"must be in [0.1, 1000] Hz, got {self.loop_rate_hz}")
        if PlaneMode(self.initial_mode) not in SUPPORTED_MODES:
            raise ConfigError(
                "initial_mode", f"{self.initial_mode!r} is not one of {SUPPORTED_MODES}"
            )


@dataclass
class AutopilotCounters:
    """What the autopilot did with the messages it was given."""

    messages: int = 0
    not_for_us: int = 0  # addressed to another system or component
    overrides_accepted: int = 0
    overrides_ignored: int = 0  # not from a ground station id (or MANUAL_CONTROL not for us)
    manual_control_accepted: int = 0
    heartbeats_to_new_peers: int = 0
    commands: int = 0
    values_rejected: int = 0  # well-formed messages carrying values we refused (NaN, out of range)
    statustext_dropped: int = 0


@dataclass(frozen=True)
class HandleResult:
    """Outcome of :meth:`Autopilot.handle`: the replies to send, and whether it was an accepted override."""

    replies: list[MAVLinkMessage]
    override_accepted: bool = False


_NO_REPLY = HandleResult([])
_OVERRIDE_ACCEPTED = HandleResult([], override_accepted=True)


def _wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` wrapped into [-pi, pi] (IEEE remainder, exact for any finite angle)."""
    return math.remainder(angle_rad, math.tau) if math.isfinite(angle_rad) else angle_rad


def _int_param(x: float, lo: int, hi: int) -> int:
    """A command parameter that must be an integer in [lo, hi] (ValueError otherwise)."""
    if not math.isfinite(x) or x != round(x) or not lo <= x <= hi:
        raise ValueError(f"{x!r} is not an integer in [{lo}, {hi}]")
    return int(x)


class _Settings:
    """What the autopilot reads of its parameters at every tick, taken at one revision of the store.

    Derived again whenever the store's revision moves (:meth:`Autopilot._settings`), so a value
    stored by PARAM_SET (or :meth:`ParameterStore.set`) is in use from the very next read, as when
    each read went to the store.
    """

    __slots__ = (
        "params",
        "revision",
        "roll_channel",
        "yaw_channel",
        "pitch_channel",
        "throttle_channel",
        "overrides_ignored",
        "receiver_ignored",
        "override_time_s",
        "roll_limit_deg",
        "gcs_sysid",
        "gcs_sysid_hi",
        "_norms",
    )

    def __init__(self, params: ParameterStore, gcs_param: str, gcs_hi_param: str | None) -> None:
        self.params = params
        self.revision = params.revision
        self.roll_channel = params.get_int(RCMAP_ROLL)
        self.yaw_channel = params.get_int(RCMAP_YAW)
        self.pitch_channel = params.get_int(RCMAP_PITCH)
        self.throttle_channel = params.get_int(RCMAP_THROTTLE)
        options = params.get_int(RC_OPTIONS)
        self.overrides_ignored = bool(options & RC_OPTION_IGNORE_OVERRIDES)
        self.receiver_ignored = bool(options & RC_OPTION_IGNORE_RECEIVER)
        self.override_time_s = params.get(RC_OVERRIDE_TIME)
        self.roll_limit_deg = params.get(LIM_ROLL_CD) / 100.0
        self.gcs_sysid = params.get_int(gcs_param)
        self.gcs_sysid_hi = None if gcs_hi_param is None else params.get_int(gcs_hi_param)
        self._norms: dict[tuple[int, int], float] = {}

    def norm(self, channel: int, pwm: int) -> float:
        """``RCn`` calibration's normalised input for ``pwm`` (the same PWM is mapped once)."""
        key = (channel, pwm)
        u = self._norms.get(key)
        if u is None:
            if len(self._norms) >= _NORMS_KEPT:
                self._norms.clear()
            u = self._norms[key] = self.params.rc_map(channel).norm_from_pwm(pwm)
        return u


class Autopilot:
    """The vehicle: simulation + parameters + modes + RC + telemetry, driven by messages and time.

    Parameters
    ----------
    config
        Behaviour and simulation settings.
    link_counters
        The link's codec counters, reported in SYS_STATUS (``errors_comm`` and ``errors_count1-3``).
    unix_offset_s
        Unix time minus the wall-clock values passed in [s] (for SYSTEM_TIME.time_unix_usec).
    """

    def __init__(
        self,
        config: AutopilotConfig | None = None,
        *,
        link_counters: CodecCounters | None = None,
        unix_offset_s: float = 0.0,
    ) -> None:
        self.config = config if config is not None else AutopilotConfig()
        self.compid = self.config.component_id
        self.sim: Plant = make_plant(self.config.sim, seed=self.config.seed)
        self.firmware = self.config.firmware
        sysid_param = SYSID_THISMAV if self.firmware is Firmware.V4_6 else MAV_SYSID
        self._gcs_param, self._gcs_hi_param = gcs_sysid_params(self.firmware)
        # the id the plant started with is its id until restarted, as SYSID_THISMAV/MAV_SYSID
        self.params = ParameterStore(
            {sysid_param: self.config.system_id, **dict(self.config.params)}, self.firmware
        )
        self.sysid = self.params.get_int(sysid_param)
        self._derived = _Settings(self.params, self._gcs_param, self._gcs_hi_param)
        self.failsafe = RadioFailsafe(
            self.firmware,
            receiver=self.config.rc_receiver,
            receiver_lost=self.config.rc_lost,
            gcs=self.config.gcs,
            gcs_lost=self.config.gcs_lost,
        )
        self._pending: list[MAVLinkMessage] = []
        self._peers: set[tuple[int, int]] = set()
        self.rc = RcOverrides()
        self.mode = PlaneMode(self.config.initial_mode)
        self.armed = self.config.armed
        self.counters = AutopilotCounters()
        self.link_counters = link_counters
        self.unix_offset_s = unix_offset_s
        self.roll_loop = RollLoop(self.sim.model.roll_loop, self.sim.aileron_full_scale_rad)
        sim_intervals = dict(DEFAULT_SIM_INTERVALS_US)
        if hasattr(self.sim.observation, "airspeed_kcas"):  # a flight model: VFR_HUD as ArduPilot sends it
            sim_intervals[ID_VFR_HUD] = VFR_HUD_INTERVAL_US
        self.sim_streams = StreamSchedule(sim_intervals)
        self.wall_streams = StreamSchedule(DEFAULT_WALL_INTERVALS_US)
        self.time_us = 0
        self._grid = self.config.grid_us
        self._loop_interval_us = max(1, round(1e6 / self.config.loop_rate_hz))
        self._next_loop_us = 0
        self._last_loop_us = 0
        self._commands = (0.0, 0.0)
        self._wall0: float | None = None
        self._timed_ids = tuple(
            i for i in self.sim_streams.ids if not (self.config.lockstep and i == ID_ATTITUDE)
        )
        self._pending_rejects = 0
        self._last_reject_report: float | None = None
        self._text_tokens = float(_TEXT_BURST)
        self._text_wall = 0.0
        self._handlers: dict[str, Callable[[MAVLinkMessage, float], HandleResult]] = {
            "HEARTBEAT": self._on_heartbeat,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_SET": self._on_param_set,
            "MANUAL_CONTROL": self._on_manual_control,
        }
        self.last_gcs_heartbeat_wall_s: float | None = None

    # ================================================================================ time ========
    @property
    def observation(self) -> Observation:
        return self.sim.observation

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    @property
    def time_boot_ms(self) -> int:
        """Simulated time in [ms] as ATTITUDE and SYSTEM_TIME carry it (rounded, as protocol.units)."""
        return ms_from_s(self.time_us / 1e6) % _U32

    @property
    def attitude_enabled(self) -> bool:
        return self.sim_streams.interval_us(ID_ATTITUDE) != DISABLED

    def start(self, wall_s: float) -> list[MAVLinkMessage]:
        """Begin at simulated t = 0 and wall time ``wall_s``: HEARTBEAT and every stream due at 0.

        In lockstep the ATTITUDE is left to the pacer.
        """
        self._wall0 = wall_s
        self._text_wall = wall_s
        self.sim_streams.start(self.time_us)
        self.wall_streams.start(0)
        self._commands = self._surface_commands()
        out = self.wall_due(wall_s)
        out += self._due_streams(wall_s)
        return out

    def advance_to(self, target_us: int, wall_s: float) -> list[MAVLinkMessage]:
        """Advance simulated time to ``target_us``; return the telemetry due at ``target_us``.

        Time moves in chunks between the grid points where the surface commands can change (a roll
        loop update, an override expiring). Streams are looked at once, at ``target_us``: each due
        stream goes out once with the state at ``target_us`` (ATTITUDE last), so a caller that is
        late gets the latest state, not a burst of stale ones. ``target_us`` should be on the grid.
        """
        g = self._grid
        fs = self.failsafe
        while self.time_us < target_us:
            t = self.time_us
            if t >= fs.next_tick_us:
                self._radio_tick()
            ail, rud = self._commands = self._surface_commands()  # may run the roll loop: first
            # the next grid point (rounding up) at which a command can change: the radio tick, the
            # roll loop, an override expiring; none can come before target_us when no grid point
            # lies between (a lockstep step is one grid interval)
            nxt = target_us
            if (t // g + 1) * g < target_us:
                c = -(-fs.next_tick_us // g) * g
                if t < c < nxt:
                    nxt = c
                if self.mode in _LOOP_MODES:
                    c = -(-self._next_loop_us // g) * g
                    if t < c < nxt:
                        nxt = c
                s = self._settings()
                timeout = s.override_time_s
                if timeout > 0.0:  # else no override expires
                    for ch in (s.roll_channel, s.yaw_channel):
                        e = self.rc.expiry_us(ch, timeout)
                        if e is not None:
                            c = -(-e // g) * g
                            if t < c < nxt:
                                nxt = c
            self.sim.step(ail, rud, (nxt - t) * 1e-6)
            self.time_us = nxt
        if self.time_us >= fs.next_tick_us:
            self._radio_tick()
            self._commands = self._surface_commands()
        out = self._take_pending()
        return out + self._due_streams(wall_s)

    def wall_due(self, wall_s: float) -> list[MAVLinkMessage]:
        """Wall-clock business due at ``wall_s``: HEARTBEAT, and the rate-limited bad-frames report."""
        out: list[MAVLinkMessage] = []
        wall_us = self._wall_us(wall_s)
        for i in self.wall_streams.due(wall_us):
            if i == ID_HEARTBEAT:
                out.append(self.heartbeat())
        if self._pending_rejects and (
            self._last_reject_report is None
            or wall_s - self._last_reject_report >= _REJECT_REPORT_S
        ):
            total = (
                self.link_counters.rejected
                if self.link_counters is not None
                else self._pending_rejects
            )
            out.append(
                self.statustext(f"plantsim: {self._pending_rejects} bad frames (total {total})")
            )
            self._pending_rejects = 0
            self._last_reject_report = wall_s
        return out

    def next_wall_deadline(self) -> float | None:
        """Wall time [s] of the next :meth:`wall_due` business, None if there is none."""
        if self._wall0 is None:
            return None
        hb = self.wall_streams.next_due_us()
        due = None if hb is None else self._wall0 + hb * 1e-6
        if self._pending_rejects:
            last = self._last_reject_report
            report = self._wall0 if last is None else last + _REJECT_REPORT_S
            if due is None or report < due:
                due = report
        return due

    def next_stream_due_us(self) -> int | None:
        """Simulated time [us] when the next timed stream falls due, rounded up onto the grid."""
        due = self.sim_streams.next_due_us(self._timed_ids)
        if due is None:
            return None
        return -(-due // self._grid) * self._grid

    def note_rejected(self, count: int = 1) -> None:
        """Record ``count`` rejected input frames for the next rate-limited STATUSTEXT."""
        self._pending_rejects += count

    def _wall_us(self, wall_s: float) -> int:
        if self._wall0 is None:
            self._wall0 = wall_s
        return int((wall_s - self._wall0) * 1e6)

    def _due_streams(self, wall_s: float) -> list[MAVLinkMessage]:
        ids = self.sim_streams.due(self.time_us, self._timed_ids)
        if not ids:
            return []
        if ID_ATTITUDE in ids:  # last, so a peer that acts on ATTITUDE has the rest already
            ids.remove(ID_ATTITUDE)
            ids.append(ID_ATTITUDE)
        return [self.build(i, wall_s) for i in ids]

    # ============================================================================ surfaces ========
    def _settings(self) -> _Settings:
        """The parameters as the ticks read them, derived again after any change to the store."""
        s = self._derived
        if s.revision != self.params.revision or s.params is not self.params:
            s = self._derived = _Settings(self.params, self._gcs_param, self._gcs_hi_param)
        return s

    def _roll_channel(self) -> int:
        return self._settings().roll_channel

    def _yaw_channel(self) -> int:
        return self._settings().yaw_channel

    def overrides_ignored(self) -> bool:
        """RC_OPTIONS bit 1: MAVLink overrides are stored but not used."""
        return self._settings().overrides_ignored

    def override_pwm(self, channel: int) -> int | None:
        """The override in force on ``channel`` and used (RC_OPTIONS, RC_OVERRIDE_TIME), or None."""
        s = self._settings()
        if s.overrides_ignored:
            return None
        return self.rc.pwm(channel, self.time_us, s.override_time_s)

    def _receiver_has_frames(self) -> bool:
        return not self._settings().receiver_ignored and self.failsafe.receiver_delivers(self.time_us)

    def receiver_pwm(self, channel: int) -> int:
        """What the receiver delivers on ``channel`` now: its last scheduled value, else its trim."""
        pwm = None
        for c in self.config.rc_schedule:  # a handful of entries: a scan is fine
            if c.channel == channel and c.time_s * 1e6 <= self.time_us:
                pwm = c.pwm
        return self.params.rc_map(channel).trim_pwm if pwm is None else pwm

    def channel_pwm(self, channel: int) -> int:
        """What RC ``channel`` reads now: its override, else the receiver (its trim unless
        ``rc_schedule`` moved it), else 0."""
        s = self._settings()  # override_pwm and _receiver_has_frames, read once
        pwm = None if s.overrides_ignored else self.rc.pwm(channel, self.time_us, s.override_time_s)
        if pwm is not None:
            return pwm
        if not s.receiver_ignored and self.failsafe.receiver_delivers(self.time_us):
            return self.receiver_pwm(channel)
        return 0

    def rc_norm(self, channel: int) -> float:
        """Normalised input of RC ``channel`` now, in [-1, 1].

        Trim (0) when nothing overrides it (the receiver's sticks are centred) and whenever RC
        failsafe is active (``control_failsafe`` sets the inputs to trim).
        """
        return self._rc_norm(self._settings(), channel)

    def _rc_norm(self, s: _Settings, channel: int) -> float:
        if self.failsafe.active:
            return 0.0
        pwm = None if s.overrides_ignored else self.rc.pwm(channel, self.time_us, s.override_time_s)
        if pwm is None:
            if not self.config.rc_schedule or not self._receiver_has_frames():
                return 0.0
            pwm = self.receiver_pwm(channel)
        return s.norm(channel, pwm)

    def is_gcs(self, sysid: int) -> bool:
        """``sysid`` is a ground station of this vehicle (SYSID_MYGCS, or the 4.7 range)."""
        s = self._settings()
        lo, hi = s.gcs_sysid, s.gcs_sysid_hi
        if hi is None or hi <= lo:
            return sysid == lo
        return lo <= sysid <= hi

    @property
    def failsafe_state(self) -> FailsafeState:
        return self.failsafe.state

    def _radio_tick(self) -> None:
        s = self._settings()
        thr = s.throttle_channel
        used = not s.overrides_ignored and self.rc.any_in_force(self.time_us, s.override_time_s)
        events = self.failsafe.tick(
            self.time_us,
            self.mode,
            self.channel_pwm(thr),
            self.params.rc_map(thr).reversed,
            used,
            self.params,
        )
        for ev in events:
            self._apply_failsafe(ev)

    def _apply_failsafe(self, ev: FailsafeEvent) -> None:
        if ev.clear_overrides:
            self.rc.clear()  # RC_Channels::clear_overrides
        if ev.mode is not None and ev.mode != self.mode:
            self.set_mode(ev.mode, by_failsafe=not ev.restore)
        self._pending.append(self.statustext(ev.text))

    def _take_pending(self) -> list[MAVLinkMessage]:
        out, self._pending = self._pending, []
        return out

    def _surface_commands(self) -> tuple[float, float]:
        s = self._settings()
        rudder = self._rc_norm(s, s.yaw_channel) * RUDDER.limit_rad
        stick = self._rc_norm(s, s.roll_channel)
        if self.mode in _LOOP_MODES:
            if self.time_us >= self._next_loop_us:
                obs = self.sim.observation
                dt = (self.time_us - self._last_loop_us) * 1e-6
                self.roll_loop.update(
                    self._bank_demand_rad(stick), obs.roll_measured_rad, obs.rollspeed_rad_s, dt
                )
                self._last_loop_us = self.time_us
                self._next_loop_us = self.time_us + self._loop_interval_us
            return self.roll_loop.output_rad, rudder
        return stick * self.sim.aileron_full_scale_rad, rudder

    def _bank_demand_rad(self, stick: float) -> float:
        limit_deg = self._settings().roll_limit_deg
        if self.mode in _STICK_MODES:
            return math.radians(stick * limit_deg)
        return math.radians(limit_deg / 3.0)  # mode_circle without a position: roll_limit / 3

    @property
    def surface_commands_rad(self) -> tuple[float, float]:
        """The (aileron, rudder) commands [rad] the actuators are following."""
        return self._commands

    # =============================================================================== modes ========
    def set_mode(self, mode: PlaneMode | int, *, by_failsafe: bool = False) -> None:
        """Change flight mode through :data:`MODE_TRANSITIONS`; a change queues a HEARTBEAT.

        ``by_failsafe`` marks the new mode as set by a radio failsafe (so the short failsafe's end
        may restore the previous one); any other change clears that mark.

        Raises
        ------
        ModeError
            For a mode number the plant does not fly, or a transition missing from the table; the
            mode is then unchanged.
        """
        try:
            new = PlaneMode(mode)
        except ValueError:
            raise ModeError(f"mode {mode!r} is not an ArduPlane mode") from None
        if (self.mode, new) not in MODE_TRANSITIONS:
            names = ", ".join(m.name for m in SUPPORTED_MODES)
            raise ModeError(f"no transition {self.mode.name} -> {new.name} (plantsim flies {names})")
        self.failsafe.mode_by_failsafe = by_failsafe
        if new == self.mode:
            return
        old = self.mode
        self.mode = new
        if old == PlaneMode.MANUAL and new in _LOOP_MODES:
            obs = self.sim.observation
            demand = self._bank_demand_rad(self.rc_norm(self._roll_channel()))
            self.roll_loop.engage(
                demand, obs.roll_measured_rad, obs.rollspeed_rad_s, self._commands[0]
            )
            self._last_loop_us = self.time_us
            self._next_loop_us = self.time_us + self._loop_interval_us
        self._commands = self._surface_commands()
        self._pending.append(self.heartbeat())

    def _set_mode_common(self, base_mode: float, custom_mode: float) -> int:
        base = _int_param(base_mode, 0, 255)
        if not base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED
        custom = _int_param(custom_mode, 0, _U32 - 1)
        try:
            self.set_mode(custom)
        except ModeError:
            return FAILED
        return ACCEPTED

    # ============================================================================ messages ========
    def handle(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        """Process one received message at wall time ``wall_s``; return the replies.

        Never raises for anything in the message: nonsense values are counted
        (``counters.values_rejected``) and answered as ArduPilot would.
        """
        self.counters.messages += 1
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if peer == (self.sysid, self.compid):
            return _NO_REPLY  # our own frames looped back
        if not self._for_us(msg):
            self.counters.not_for_us += 1
            return _NO_REPLY
        first: list[MAVLinkMessage] = []
        if peer not in self._peers:
            self._peers.add(peer)  # say who we are at once, not up to 1 s later
            self.counters.heartbeats_to_new_peers += 1
            first.append(self.heartbeat())
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return HandleResult(first + self._take_pending()) if first or self._pending else _NO_REPLY
        try:
            result = handler(msg, wall_s)
        except (ValueError, TypeError, OverflowError, UnicodeError) as exc:
            self.counters.values_rejected += 1
            text = self.offer_text(f"plantsim: bad {msg.get_type()}: {exc}", wall_s)
            result = HandleResult([text] if text is not None else [])
        if first or self._pending:
            pending = self._take_pending()
            return HandleResult(first + result.replies + pending, result.override_accepted)
        return result

    def _for_us(self, msg: MAVLinkMessage) -> bool:
        ts = getattr(msg, "target_system", None)
        if ts is None:
            return True
        if ts not in (0, self.sysid):
            return False
        tc = getattr(msg, "target_component", None)
        return ts == 0 or tc is None or tc in (0, self.compid)

    def _on_heartbeat(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        if self.is_gcs(msg.get_srcSystem()):
            self.last_gcs_heartbeat_wall_s = wall_s
            self.failsafe.gcs_seen(self.time_us)
        return _NO_REPLY

    def _on_rc_override(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        if not self.is_gcs(msg.get_srcSystem()):
            self.counters.overrides_ignored += 1
            return _NO_REPLY
        self.rc.apply(override_values(msg), self.time_us)
        self.failsafe.note_override()
        self.failsafe.gcs_seen(self.time_us)  # an override is a heartbeat from the GCS
        self.counters.overrides_accepted += 1
        if self.mode == PlaneMode.MANUAL:
            self._commands = self._surface_commands()
        return _OVERRIDE_ACCEPTED

    def _on_manual_control(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        # GCS_MAVLINK::handle_manual_control: from our GCS, and target must be our id (0 is not)
        if not self.is_gcs(msg.get_srcSystem()) or int(msg.target) != self.sysid:
            self.counters.overrides_ignored += 1
            return _NO_REPLY
        s = self._settings()
        channels = {
            "y": s.roll_channel,
            "x": s.pitch_channel,
            "z": s.throttle_channel,
            "r": s.yaw_channel,
        }
        for axis, (offset, scaler, rev) in MANUAL_CONTROL_AXES.items():
            ch = channels[axis]
            m = self.params.rc_map(ch)
            pwm = manual_control_pwm(int(getattr(msg, axis)), offset, scaler, rev, m.min_pwm, m.max_pwm)
            self.rc.set(ch, pwm, self.time_us)
        self.failsafe.note_override()
        self.failsafe.gcs_seen(self.time_us)
        self.counters.manual_control_accepted += 1
        if self.mode == PlaneMode.MANUAL:
            self._commands = self._surface_commands()
        return _OVERRIDE_ACCEPTED

    def _on_command_long(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        return self._command(msg, int(msg.command), p, wall_s)

    def _on_command_int(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        return self._command(msg, int(msg.command), p, wall_s)

    def _command(
        self, msg: MAVLinkMessage, command: int, p: list[float], wall_s: float
    ) -> HandleResult:
        self.counters.commands += 1
        before: list[MAVLinkMessage] = []
        after: list[MAVLinkMessage] = []
        try:
            if command == MAV_CMD_SET_MESSAGE_INTERVAL:
                result = self._set_message_interval(p[0], p[1], before, wall_s)
            elif command == MAV_CMD_GET_MESSAGE_INTERVAL:
                msg_id = _int_param(p[0], 0, 2**24 - 1)
                before.append(
                    dialect.MAVLink_message_interval_message(msg_id, self._interval_report(msg_id))
                )
                result = ACCEPTED
            elif command == MAV_CMD_REQUEST_MESSAGE:
                msg_id = _int_param(p[0], 0, 2**24 - 1)
                if msg_id in self.sim_streams or msg_id in self.wall_streams:
                    after.append(self.build(msg_id, wall_s))
                    result = ACCEPTED
                else:
                    result = DENIED
            elif command == MAV_CMD_DO_SET_MODE:
                result = self._set_mode_common(p[0], p[1])
            elif command == MAV_CMD_COMPONENT_ARM_DISARM:
                arm = _int_param(p[0], 0, 1)
                self.armed = bool(arm)
                result = ACCEPTED
            else:
                result = UNSUPPORTED
        except ValueError:
            self.counters.values_rejected += 1
            result = DENIED
        ack = self.command_ack(command, result, msg.get_srcSystem(), msg.get_srcComponent())
        return HandleResult([*before, ack, *after])

    def _set_message_interval(
        self, msg_id_f: float, interval_f: float, out: list[MAVLinkMessage], wall_s: float
    ) -> int:
        msg_id = _int_param(msg_id_f, 0, 2**24 - 1)
        if not math.isfinite(interval_f) or interval_f < -1:
            raise ValueError(f"interval {interval_f!r} us")
        interval = -1 if interval_f < 0 else int(round(interval_f))
        if msg_id in self.sim_streams:
            self.sim_streams.set_interval(msg_id, interval, self.time_us)
            if self.config.lockstep and msg_id == ID_ATTITUDE and interval > 0:
                period = self._grid
                if interval != period:
                    text = self.offer_text(
                        f"plantsim: lockstep ATTITUDE follows the {period} us step", wall_s
                    )
                    if text is not None:
                        out.append(text)
            return ACCEPTED
        if msg_id in self.wall_streams:
            self.wall_streams.set_interval(msg_id, interval, self._wall_us(wall_s))
            return ACCEPTED
        text = self.offer_text(f"plantsim: no stream for message id {msg_id}", wall_s)
        if text is not None:
            out.append(text)
        return DENIED

    def _interval_report(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 off, 0 not available, else the interval."""
        for sched in (self.sim_streams, self.wall_streams):
            if msg_id in sched:
                iv = sched.interval_us(msg_id)
                if self.config.lockstep and msg_id == ID_ATTITUDE and iv != DISABLED:
                    return self._grid
                return iv
        return 0

    def _on_set_mode(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        try:
            result = self._set_mode_common(float(msg.base_mode), float(msg.custom_mode))
        except ValueError:
            self.counters.values_rejected += 1
            result = DENIED
        return HandleResult(
            [self.command_ack(ID_SET_MODE, result, msg.get_srcSystem(), msg.get_srcComponent())]
        )

    def _on_param_request_read(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        index = int(msg.param_index)
        if index != -1:
            try:
                name = self.params.name_at(index)
            except IndexError:
                return _NO_REPLY
        else:
            name = param_id_str(msg.param_id)
            if name not in self.params:
                return _NO_REPLY
        return HandleResult([self.param_value(name)])

    def _on_param_request_list(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        return HandleResult([self.param_value(name) for name in self.params])

    def _on_param_set(self, msg: MAVLinkMessage, wall_s: float) -> HandleResult:
        name = param_id_str(msg.param_id)
        if name not in self.params:
            text = self.offer_text(f"plantsim: unknown parameter {name[:PARAM_ID_LEN]}", wall_s)
            return HandleResult([text] if text is not None else [])
        try:
            self.params.set(name, float(msg.param_value))
        except ConfigError as exc:
            self.counters.values_rejected += 1
            replies = [self.param_value(name)]
            text = self.offer_text(f"plantsim: {exc}", wall_s)
            if text is not None:
                replies.append(text)
            return HandleResult(replies)
        if self.mode == PlaneMode.MANUAL:
            self._commands = self._surface_commands()
        return HandleResult([self.param_value(name)])

    # ============================================================================ builders ========
    def build(self, msg_id: int, wall_s: float) -> MAVLinkMessage:
        """The current message ``msg_id`` (one of the streamed ones)."""
        if msg_id == ID_ATTITUDE:
            return self.attitude()
        if msg_id == ID_SERVO_OUTPUT_RAW:
            return self.servo_output_raw()
        if msg_id == ID_RC_CHANNELS:
            return self.rc_channels()
        if msg_id == ID_SYS_STATUS:
            return self.sys_status()
        if msg_id == ID_VFR_HUD:
            return self.vfr_hud()
        if msg_id == ID_SYSTEM_TIME:
            return self.system_time(wall_s)
        if msg_id == ID_HEARTBEAT:
            return self.heartbeat()
        raise KeyError(msg_id)

    def heartbeat(self) -> MAVLinkMessage:
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | dialect.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode != PlaneMode.MANUAL:
            base |= dialect.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in (PlaneMode.CIRCLE, PlaneMode.RTL):
            base |= dialect.MAV_MODE_FLAG_GUIDED_ENABLED  # GCS_MAVLINK_Plane::base_mode
        if self.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        return dialect.MAVLink_heartbeat_message(
            dialect.MAV_TYPE_FIXED_WING,
            dialect.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            int(self.mode),
            dialect.MAV_STATE_ACTIVE if self.armed else dialect.MAV_STATE_STANDBY,
            3,
        )

    def attitude(self) -> MAVLinkMessage:
        """ATTITUDE as an autopilot sends it: angles wrapped to [-pi, pi], the trim pitch, body rates.

        pitch is the airframe's trim pitch (the lateral models hold it; :data:`TRIM_PITCH_RAD`),
        rollspeed/yawspeed the body rates p and r of the model (for thesis-roll, p is the
        derivative of the model's roll output and r is 0).
        """
        obs = self.sim.observation
        return dialect.MAVLink_attitude_message(
            self.time_boot_ms,
            _wrap_pi(obs.roll_measured_rad),
            getattr(obs, "pitch_rad", TRIM_PITCH_RAD),  # a flight model has its own (plantsim.jsbsim_plant)
            _wrap_pi(obs.yaw_rad),
            obs.rollspeed_rad_s,
            getattr(obs, "pitchspeed_rad_s", 0.0),
            obs.yawspeed_rad_s,
        )

    def servo_pwm(self) -> tuple[int, int, int, int]:
        """SERVO1-4 PWM [us]: actual aileron, elevator and throttle inputs, actual rudder."""
        ail, rud = self.sim.surfaces_rad
        p = self.params
        s = self._settings()
        return (
            p.servo_map(1).pwm_from_norm(ail / self.sim.aileron_full_scale_rad),
            p.servo_map(2).pwm_from_norm(self.rc_norm(s.pitch_channel)),
            p.servo_map(3).pwm_from_norm(self.rc_norm(s.throttle_channel)),
            p.servo_map(4).pwm_from_norm(rud / RUDDER.limit_rad),
        )

    def servo_output_raw(self) -> MAVLinkMessage:
        s1, s2, s3, s4 = self.servo_pwm()
        return dialect.MAVLink_servo_output_raw_message(
            self.time_us % _U32, 0, s1, s2, s3, s4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def rc_channels(self) -> MAVLinkMessage:
        """RC_CHANNELS as ArduPilot sends it: what each channel reads (override, else receiver).

        ``chancount`` is 16 while the receiver delivers frames and 0 without one; a channel with
        neither an override nor a receiver reads 0. rssi 255: unknown.
        """
        chans = [self.channel_pwm(ch) for ch in range(1, 17)] + [0, 0]
        count = 16 if self._receiver_has_frames() else 0
        return dialect.MAVLink_rc_channels_message(self.time_boot_ms, count, *chans, 255)

    def vfr_hud(self) -> MAVLinkMessage:
        """VFR_HUD as ArduPilot sends it: airspeed (the flight model's calibrated airspeed) and
        groundspeed [m/s], heading [deg], throttle [%], altitude [m], climb [m/s]."""
        obs = self.sim.observation
        v = float(getattr(obs, "airspeed_kcas", 0.0)) * _KT_M_S
        throttle = int(round(100.0 * float(getattr(obs, "throttle_norm", 0.0))))
        return dialect.MAVLink_vfr_hud_message(
            v, float(getattr(obs, "groundspeed_m_s", v)), int(round(math.degrees(obs.yaw_rad))) % 360,
            max(0, min(100, throttle)), float(getattr(obs, "height_ft", 0.0)) * 0.3048,
            float(getattr(obs, "climb_m_s", 0.0)))

    def sys_status(self) -> MAVLinkMessage:
        lc = self.link_counters
        bad_crc = lc.bad_crc if lc else 0
        unknown = lc.unknown_id if lc else 0
        partial = lc.partial_dropped if lc else 0
        rejected = (lc.rejected if lc else 0) + self.counters.values_rejected
        present, enabled, health = self.sensor_bits()
        return dialect.MAVLink_sys_status_message(
            present,
            enabled,
            health,
            0,
            12600,
            -1,
            -1,
            0,
            min(_U16, rejected),
            min(_U16, bad_crc),
            min(_U16, unknown),
            min(_U16, partial),
            min(_U16, self.counters.values_rejected),
        )

    def sensor_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS (present, enabled, health) bits now."""
        present, enabled, health = _PRESENT_ALWAYS, _ENABLED_ALWAYS, _HEALTHY_ALWAYS
        health |= _D.MAV_SYS_STATUS_PREARM_CHECK  # armed, or checks passing: nothing here fails
        if self.mode != PlaneMode.MANUAL:
            enabled |= _STABILIZING
            health |= _STABILIZING
        if self.mode in (PlaneMode.CIRCLE, PlaneMode.RTL):
            enabled |= _NAVIGATING
            health |= _NAVIGATING
        if self.failsafe.receiver or self.counters.overrides_accepted or self.counters.manual_control_accepted:
            present |= _RC_RECEIVER  # rc().has_ever_seen_rc_input()
            enabled |= _RC_RECEIVER
            if not self.failsafe.rc_failsafe:
                health |= _RC_RECEIVER
        return present, enabled, health

    def system_time(self, wall_s: float) -> MAVLinkMessage:
        unix_us = max(0, int(round((wall_s + self.unix_offset_s) * 1e6)))
        return dialect.MAVLink_system_time_message(unix_us, self.time_boot_ms)

    def param_value(self, name: str) -> MAVLinkMessage:
        spec = self.params.spec(name)
        return dialect.MAVLink_param_value_message(
            param_id_bytes(name),
            self.params.get(name),
            int(spec.type),
            len(self.params),
            self.params.index(name),
        )

    def command_ack(
        self, command: int, result: int, target_system: int, target_component: int
    ) -> MAVLinkMessage:
        return dialect.MAVLink_command_ack_message(
            command, result, 0, 0, target_system, target_component
        )

    def statustext(self, text: str, severity: int = dialect.MAV_SEVERITY_WARNING) -> MAVLinkMessage:
        raw = text.encode("ascii", errors="replace")[:_TEXT_LEN]
        return dialect.MAVLink_statustext_message(severity, raw)

    def offer_text(
        self, text: str, wall_s: float, severity: int = dialect.MAV_SEVERITY_WARNING
    ) -> MAVLinkMessage | None:
        """A STATUSTEXT, unless the rate limit (a bucket of 5, 5 per second) has run out."""
        self._text_tokens = min(
            _TEXT_BURST, self._text_tokens + (wall_s - self._text_wall) * _TEXT_RATE_PER_S
        )
        self._text_wall = wall_s
        if self._text_tokens < 1.0:
            self.counters.statustext_dropped += 1
            return None
        self._text_tokens -= 1.0
        return self.statustext(text, severity)
