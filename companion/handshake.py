"""Start-up exchange with an autopilot: stream rates (511), the RC mapping, and whether overrides will count.

Sans-I/O: messages and the time go in, messages to send come out; retries run on the time argument.

Besides RCMAP_ROLL and RC<n>_MIN/TRIM/MAX/REVERSED the handshake reads the parameters that decide
whether ArduPilot will obey our overrides at all, and refuses (:attr:`Handshake.refusals`, each
naming the parameter, its value, what goes wrong and the fix) when it would not:

- the ground station id: ``SYSID_MYGCS`` (ArduPilot 4.6 and older) or ``MAV_GCS_SYSID`` with
  ``MAV_GCS_SYSID_HI`` (4.7: with HI above MAV_GCS_SYSID every id in between is a ground station).
  Both names are asked for; an autopilot answers only the one it has, and the first answer decides.
  Overrides (RC_CHANNELS_OVERRIDE and MANUAL_CONTROL) from any other system id are ignored;
- ``RC_OPTIONS`` bit 1: overrides are ignored;
- ``RC_OVERRIDE_TIME``: 0 disables overrides; a timeout shorter than two loop periods drops the
  aileron back to the radio between our messages; negative (never times out) is accepted with a
  warning, since an override then outlives a dead companion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from protocol import ids
from protocol.errors import ConfigError, RemoteProtocolError
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.params import (
    MAV_GCS_SYSID,
    MAV_GCS_SYSID_HI,
    RC_OPTION_IGNORE_OVERRIDES,
    RC_OPTIONS,
    RC_OVERRIDE_TIME,
    RCMAP_ROLL,
    SYSID_MYGCS,
    param_id_str,
)
from protocol.pwm import RcChannelMap

__all__ = ["Handshake", "RcConfig", "GcsIds", "Refusal"]

_INTERVAL = "#interval:"  # pending-request key prefix of a SET_MESSAGE_INTERVAL, then the message id
_OVERRIDE_PERIODS = 2.0  # RC_OVERRIDE_TIME must cover at least this many loop periods


@dataclass(frozen=True)
class RcConfig:
    """Which RC channel is the aileron and how it maps PWM."""

    roll_channel: int = 1
    rc_map: RcChannelMap = RcChannelMap()


@dataclass(frozen=True)
class GcsIds:
    """The autopilot's ground station ids: the parameter that holds them and the range ``lo..hi``."""

    param: str  # SYSID_MYGCS or MAV_GCS_SYSID
    lo: int
    hi_param: str | None = None  # MAV_GCS_SYSID_HI on 4.7
    hi_value: int | None = None  # its raw value (a range only when above lo)

    @property
    def hi(self) -> int:
        return self.hi_value if self.hi_value is not None and self.hi_value > self.lo else self.lo

    def allows(self, sysid: int) -> bool:
        return self.lo <= sysid <= self.hi

    def describe(self) -> str:
        if self.hi_param is None:
            return f"{self.param}={self.lo}"
        return f"{self.param}={self.lo}, {self.hi_param}={self.hi_value}"


@dataclass(frozen=True)
class Refusal:
    """Why the autopilot would ignore or drop our overrides, as data (recorded) and as words."""

    param: str
    value: float
    problem: str
    fix: str

    def text(self) -> str:
        return f"{self.param}={self.value:g}: {self.problem}; fix: {self.fix}"

    def as_dict(self) -> dict[str, object]:
        return {"param": self.param, "value": self.value, "problem": self.problem, "fix": self.fix}


@dataclass
class Handshake:
    """Request stream intervals; read the RC mapping and the override rules; judge them.

    Parameters
    ----------
    target_system, target_component
        The autopilot.
    attitude_interval_us
        The ATTITUDE interval to request [us].
    sysid
        Our own system id (checked against the ground station ids).
    period_s
        The loop period [s] (RC_OVERRIDE_TIME must cover two of them).
    extra_intervals_us
        Further streams to request: message id -> interval [us] (RC_CHANNELS for an engage switch).
    retry_s
        Time between retries of an unanswered request [s].
    max_tries
        Tries per request before giving up on it (an interval) or failing (the parameters).
    """

    target_system: int
    target_component: int
    attitude_interval_us: int
    sysid: int = ids.GCS_SYSID
    period_s: float = 0.02
    extra_intervals_us: dict[int, int] = field(default_factory=dict)
    retry_s: float = 1.0
    max_tries: int = 5
    interval_result: int | None = None  # MAV_RESULT of the ATTITUDE 511 ACK, None if never answered
    interval_results: dict[int, int] = field(default_factory=dict)  # message id -> MAV_RESULT
    params: dict[str, float] = field(default_factory=dict)
    failed: str | None = None
    warnings: list[str] = field(default_factory=list)
    _pending: dict[str, tuple[float, int]] = field(default_factory=dict)  # key -> (last sent, tries)
    _intervals_done: set[int] = field(default_factory=set)

    # -- what we need --------------------------------------------------------------------------
    def _intervals(self) -> dict[int, int]:
        return {dialect.MAVLINK_MSG_ID_ATTITUDE: self.attitude_interval_us, **self.extra_intervals_us}

    def _wanted_params(self) -> list[str]:
        want = [n for n in (RC_OPTIONS, RC_OVERRIDE_TIME) if n not in self.params]
        if SYSID_MYGCS not in self.params and MAV_GCS_SYSID not in self.params:
            want += [SYSID_MYGCS, MAV_GCS_SYSID]  # the autopilot answers the one it has
        elif MAV_GCS_SYSID in self.params and MAV_GCS_SYSID_HI not in self.params:
            want.append(MAV_GCS_SYSID_HI)
        if RCMAP_ROLL not in self.params:
            return [RCMAP_ROLL, *want]
        ch = int(self.params[RCMAP_ROLL])
        return want + [f"RC{ch}_{s}" for s in ("MIN", "TRIM", "MAX", "REVERSED") if f"RC{ch}_{s}" not in self.params]

    def _wanted_intervals(self) -> list[int]:
        return [i for i in self._intervals() if i not in self._intervals_done]

    @property
    def done(self) -> bool:
        return self.failed is None and not self._wanted_intervals() and not self._wanted_params()

    def result(self) -> RcConfig:
        """The roll channel and its PWM map as the autopilot's parameters give them.

        Raises
        ------
        RemoteProtocolError
            When the autopilot's RC parameters make no usable map (the peer's values, not ours).
        """
        ch = int(self.params[RCMAP_ROLL])
        try:
            rc = RcChannelMap(
                min_pwm=int(self.params[f"RC{ch}_MIN"]),
                trim_pwm=int(self.params[f"RC{ch}_TRIM"]),
                max_pwm=int(self.params[f"RC{ch}_MAX"]),
                reversed=bool(int(self.params[f"RC{ch}_REVERSED"])),
            )
        except ConfigError as exc:
            raise RemoteProtocolError(f"the autopilot's RC{ch} parameters: {exc}") from exc
        return RcConfig(roll_channel=ch, rc_map=rc)

    def gcs_ids(self) -> GcsIds | None:
        """The ground station ids read (None until the parameters are in)."""
        if SYSID_MYGCS in self.params:
            return GcsIds(SYSID_MYGCS, int(self.params[SYSID_MYGCS]))
        if MAV_GCS_SYSID in self.params and MAV_GCS_SYSID_HI in self.params:
            return GcsIds(MAV_GCS_SYSID, int(self.params[MAV_GCS_SYSID]), MAV_GCS_SYSID_HI,
                          int(self.params[MAV_GCS_SYSID_HI]))
        return None

    def refusals(self) -> list[Refusal]:
        """Everything that would make the autopilot ignore or drop our overrides (empty: fly)."""
        out: list[Refusal] = []
        gcs = self.gcs_ids()
        if gcs is not None and not gcs.allows(self.sysid):
            if gcs.hi_param is None:
                fix = f"run the companion with --sysid {gcs.lo}, or set {gcs.param}={self.sysid}"
            else:
                fix = (f"run the companion with --sysid {gcs.lo}, or make the range include {self.sysid} "
                       f"(e.g. {gcs.param}={min(gcs.lo, self.sysid)} {gcs.hi_param}={max(gcs.hi, self.sysid)})")
            out.append(Refusal(
                gcs.param, float(gcs.lo),
                f"our system id {self.sysid} is not a ground station id of this autopilot ({gcs.describe()}): "
                "it ignores overrides from us", fix,
            ))
        if RC_OPTIONS in self.params:
            opts = int(self.params[RC_OPTIONS])
            if opts & RC_OPTION_IGNORE_OVERRIDES:
                out.append(Refusal(
                    RC_OPTIONS, float(opts), "bit 1 (value 2) is set: the autopilot ignores MAVLink overrides",
                    f"clear bit 1: set RC_OPTIONS={opts & ~RC_OPTION_IGNORE_OVERRIDES}",
                ))
        if RC_OVERRIDE_TIME in self.params:
            t = float(self.params[RC_OVERRIDE_TIME])
            if t == 0.0:
                out.append(Refusal(RC_OVERRIDE_TIME, t, "0 disables RC overrides",
                                   "set RC_OVERRIDE_TIME=3 (seconds; ArduPilot's default)"))
            elif 0.0 < t < _OVERRIDE_PERIODS * self.period_s:
                out.append(Refusal(
                    RC_OVERRIDE_TIME, t,
                    f"shorter than two loop periods ({_OVERRIDE_PERIODS * self.period_s:g} s): the aileron "
                    "would drop back to the radio between our messages",
                    "set RC_OVERRIDE_TIME=3, or fly a faster --rate",
                ))
        return out

    def check_warnings(self) -> list[str]:
        """Settings that work but deserve a word (RC_OVERRIDE_TIME < 0)."""
        t = self.params.get(RC_OVERRIDE_TIME)
        if t is not None and t < 0:
            return [f"RC_OVERRIDE_TIME={t:g}: overrides never time out, so an aileron command outlives a "
                    "companion that dies without releasing; 3 s (the default) is safer"]
        return []

    # -- messages ------------------------------------------------------------------------------
    def _interval_msg(self, msg_id: int) -> MAVLinkMessage:
        return dialect.MAVLink_command_long_message(
            self.target_system, self.target_component, ids.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            float(msg_id), float(self._intervals()[msg_id]), 0, 0, 0, 0, 0,
        )

    def _param_msg(self, name: str) -> MAVLinkMessage:
        return dialect.MAVLink_param_request_read_message(
            self.target_system, self.target_component, name.encode("ascii"), -1
        )

    def poll(self, now_s: float) -> list[MAVLinkMessage]:
        """Messages due now: first requests and retries."""
        if self.failed is not None:
            return []
        out: list[MAVLinkMessage] = []
        # one interval request at a time: a COMMAND_ACK does not say which message it answers
        keys = [f"{_INTERVAL}{i}" for i in self._wanted_intervals()[:1]] + self._wanted_params()
        gcs_names = (SYSID_MYGCS, MAV_GCS_SYSID)
        for key in keys:
            last, tries = self._pending.get(key, (-1e18, 0))
            if now_s - last < self.retry_s:
                continue
            if tries >= self.max_tries:
                if key.startswith(_INTERVAL):
                    msg_id = int(key[len(_INTERVAL):])
                    self._intervals_done.add(msg_id)
                    name = dialect.mavlink_map[msg_id].msgname if msg_id in dialect.mavlink_map else str(msg_id)
                    self.warnings.append(
                        f"no COMMAND_ACK for SET_MESSAGE_INTERVAL({name}) after {tries} tries; flying on the autopilot's own rate"
                    )
                    continue
                if key in gcs_names:
                    self.failed = (f"neither {SYSID_MYGCS} nor {MAV_GCS_SYSID} answered after {tries} tries "
                                   "(not an ArduPilot, or the link drops replies)")
                else:
                    self.failed = f"parameter {key} not answered after {tries} tries"
                return []
            self._pending[key] = (now_s, tries + 1)
            if key.startswith(_INTERVAL):
                out.append(self._interval_msg(int(key[len(_INTERVAL):])))
            else:
                out.append(self._param_msg(key))
        return out

    def on_message(self, msg: MAVLinkMessage, now_s: float) -> list[MAVLinkMessage]:
        """Take a message from the autopilot; return follow-up requests (may be empty)."""
        if msg.get_srcSystem() != self.target_system:
            return []
        name = msg.get_type()
        if name == "COMMAND_ACK" and msg.command == ids.MAV_CMD_SET_MESSAGE_INTERVAL:
            # an ACK does not say which message it was for: it answers the oldest outstanding request
            waiting = self._wanted_intervals()
            if not waiting:
                return []
            msg_id = waiting[0]
            self._intervals_done.add(msg_id)
            self.interval_results[msg_id] = int(msg.result)
            if msg_id == dialect.MAVLINK_MSG_ID_ATTITUDE:
                self.interval_result = int(msg.result)
            if msg.result != dialect.MAV_RESULT_ACCEPTED:
                mname = dialect.mavlink_map[msg_id].msgname
                self.warnings.append(
                    f"SET_MESSAGE_INTERVAL({mname}) answered with result {msg.result}; flying on the autopilot's own rate"
                )
            return self.poll(now_s)
        if name == "PARAM_VALUE":
            pname = param_id_str(msg.param_id)
            known = (RCMAP_ROLL, RC_OPTIONS, RC_OVERRIDE_TIME, SYSID_MYGCS, MAV_GCS_SYSID, MAV_GCS_SYSID_HI)
            if pname in known or (pname.startswith("RC") and "_" in pname):
                value = float(msg.param_value)
                if not math.isfinite(value) or (pname == RCMAP_ROLL and not 1 <= value <= 18):
                    self.warnings.append(f"ignored {pname} = {value!r} from the autopilot")
                    return []
                self.params[pname] = value
                self._pending.pop(pname, None)
                if pname in (SYSID_MYGCS, MAV_GCS_SYSID):
                    for other in (SYSID_MYGCS, MAV_GCS_SYSID):
                        self._pending.pop(other, None)
                return self.poll(now_s)
        return []
