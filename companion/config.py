"""The companion's run configuration: one frozen dataclass, validated at start-up (options named)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

from companion.controller import ControllerSpec
from companion.design.models import Model, RollModel
from companion.envelope import EnvelopeLimits
from companion.references import ReferencePlan
from companion.registry import DEFAULT_KIND, ControllerKind, controller_kind, entry, kind_name
from protocol import ids
from protocol.clock import ClockKind
from protocol.connection import parse_connection
from protocol.errors import ConfigError

if TYPE_CHECKING:
    from companion.excitation import Excitation

__all__ = ["OutputKind", "CompanionConfig", "parse_params", "DEFAULT_PLAN_PREVIEW_S"]

DEFAULT_PLAN_PREVIEW_S = 20.0
"""A previewing kind's (ff-2dof's) look-ahead on a plan when --preview is not given [s]: the slow RHP zero's
anti-causal tail decays as exp(-0.25 t), to about 0.3 % of the step's undershoot in 20 s."""


class OutputKind(str, Enum):
    RC_OVERRIDE = "rc-override"  # RC_CHANNELS_OVERRIDE on RCMAP_ROLL
    MANUAL_CONTROL = "manual-control"  # MANUAL_CONTROL y (ArduPlane: onto the roll channel)


@dataclass(frozen=True)
class CompanionConfig:
    """Everything a run needs. Angles [rad], times [s], rates [Hz]."""

    connect: str = "udpin:127.0.0.1:14550"
    baud: int | None = None  # None: DEVICE,BAUD or protocol.connection.DEFAULT_BAUD
    sysid: int = ids.GCS_SYSID
    compid: int = ids.COMPANION_COMPID
    target_sysid: int | None = None  # None: the first autopilot that sends a heartbeat
    rate_hz: float = 50.0
    clock: ClockKind = ClockKind.REALTIME
    controller: str = DEFAULT_KIND  # a registered kind (companion.registry); a built-in's name is converted
    model: Model | RollModel = Model.THESIS_ROLL  # likewise; a RollModel from a model file (--model PATH.toml)
    model_source: str | None = None  # the model file's path, recorded so a tool can find the model
    reference_airspeed_m_s: float | None = None  # the model file's airspeed_m_s: the loop is scaled by it / VFR_HUD's
    params: dict[str, float] = field(default_factory=dict)
    reference: str = "step"
    reference_plan: ReferencePlan | None = None  # a planned manoeuvre (--reference-file): replaces reference
    preview_s: float | None = None  # look-ahead on the reference (plan, ff-2dof); None: 20 s with a plan, else 0
    amplitude_rad: float = math.radians(30.0)
    reference_start_s: float = 1.0  # after engage
    bank_limit_rad: float = math.radians(45.0)
    aileron_limit_rad: float = math.radians(21.5)
    duration_s: float = 120.0  # after engage; <= 0 runs until stopped
    heartbeat_timeout_s: float = 3.0
    stale_ticks: int = 3
    stale_timeout_s: float | None = None  # None: 0.5 s realtime, 2 s lockstep (plant re-sends after 0.5 s)
    connect_timeout_s: float = 0.0  # <= 0: wait for the autopilot forever
    spin_s: float = 0.0005  # realtime: busy-wait this long before each deadline for precision
    phase_lock: bool = True  # realtime: shift the schedule's phase to just after ATTITUDE arrivals
    record: str | None = None
    record_max_bytes: int = 0  # 0: no cap
    live: str | None = None  # [HOST:]PORT: serve what is recorded over the Foxglove WebSocket protocol
    signing_key_file: str | None = None  # where the key comes from; the key itself is never in the config
    signing_key_env: str | None = None
    require_signing: bool = False  # drop unsigned or badly signed input
    # envelope protection (companion.envelope; thresholds and why in the README's "Envelope protection")
    envelope: bool = True
    max_bank_rad: float = math.radians(60.0)
    max_roll_rate_rad_s: float = math.radians(90.0)
    wrong_way_s: float = 2.0
    saturation_s: float = 5.0
    max_excursion: float = 1.0  # wrong-way roll run, as a fraction of the error it had to correct
    servo_tolerance: float = 0.10  # normalised (of the half throw)
    servo_s: float = 1.0
    servo_channel: int | None = None  # SERVO_OUTPUT_RAW output of the aileron; None: same number as RCMAP_ROLL
    max_reengagements: int = 3  # automatic re-engagements after link failsafes, per explicit engagement
    overwrite: bool = False  # --record may replace an existing file
    # -- the real aircraft: link, output, pilot consent, shadow mode, ground station watch --------
    flow_control: bool = False  # serial RTS/CTS
    output: OutputKind = OutputKind.RC_OVERRIDE
    engage_channel: int | None = None  # RC channel that must be high to engage (None: MANUAL alone)
    engage_threshold_pwm: int = 1800  # [us] above this the engage channel is high
    dry_run: bool = False  # run and record the loop, send no override
    gcs_timeout_s: float = 0.0  # > 0: release when the ground station's heartbeats stop this long
    config_file: str | None = None  # where the options came from (recorded)
    excitation: Excitation | None = None  # open-loop aileron about trim in place of the controller (--excite)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "controller", controller_kind(self.controller))
        except ConfigError as exc:
            raise ConfigError("--controller", exc.message) from None
        try:
            if not isinstance(self.model, RollModel):
                object.__setattr__(self, "model", Model(self.model))
        except ValueError:
            known = ", ".join(m.value for m in Model)
            raise ConfigError("--model", f"unknown model {self.model!r}; known: {known}") from None
        try:
            object.__setattr__(self, "output", OutputKind(self.output))
        except ValueError:
            known = ", ".join(o.value for o in OutputKind)
            raise ConfigError("--output", f"unknown output {self.output!r}; known: {known}") from None
        parse_connection(self.connect, baud=self.baud)  # ConfigError naming --connect or --baud
        if self.engage_channel is not None and not (1 <= self.engage_channel <= 18):
            raise ConfigError("--engage-channel", f"must be an RC channel 1..18, got {self.engage_channel}")
        if not (800 <= self.engage_threshold_pwm <= 2200):
            raise ConfigError("--engage-threshold", f"must be within 800..2200 us, got {self.engage_threshold_pwm}")
        if self.dry_run and self.clock == ClockKind.LOCKSTEP:
            raise ConfigError("--dry-run", "needs --clock realtime: a lockstep plant advances only on the "
                              "overrides a dry run never sends")
        if not (math.isfinite(self.gcs_timeout_s) and self.gcs_timeout_s >= 0):
            raise ConfigError("--gcs-timeout", f"must be >= 0 s, got {self.gcs_timeout_s}")
        if self.preview_s is not None and not (math.isfinite(self.preview_s) and 0.0 <= self.preview_s <= 60.0):
            raise ConfigError("--preview", f"must be within 0..60 s, got {self.preview_s:g}")
        if self.effective_preview_s > 0.0 and not entry(self.controller).preview:
            raise ConfigError("--preview", f"{kind_name(self.controller)} does not look ahead on the reference"
                                           + (" (a plan without preview: --preview 0)" if self.reference_plan else ""))
        if not (0 < self.sysid < 256):
            raise ConfigError("--sysid", f"must be 1..255, got {self.sysid}")
        if not (0 <= self.compid < 256):
            raise ConfigError("--compid", f"must be 0..255, got {self.compid}")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 2000.0):
            raise ConfigError("--rate", f"must be within 1..2000 Hz, got {self.rate_hz}")
        if not (math.isfinite(self.amplitude_rad) and abs(self.amplitude_rad) <= math.radians(90)):
            raise ConfigError("--amplitude", f"must be within +-90 deg, got {math.degrees(self.amplitude_rad):g}")
        if not (0 < self.bank_limit_rad <= math.radians(90)):
            raise ConfigError("--bank-limit", f"must be within (0, 90] deg, got {math.degrees(self.bank_limit_rad):g}")
        if not (0 < self.aileron_limit_rad <= math.radians(60)):
            raise ConfigError("--aileron-limit", f"must be within (0, 60] deg, got {math.degrees(self.aileron_limit_rad):g}")
        if self.record_max_bytes < 0:
            raise ConfigError("--record-max-mb", f"must be >= 0, got {self.record_max_bytes / 1e6:g}")
        if self.live is not None:
            from companion.live import parse_live_address

            parse_live_address(self.live)
            if not self.record:
                raise ConfigError("--live", "needs --record PATH: the live view serves what is recorded, as it is written")
        if self.stale_ticks < 1:
            raise ConfigError("--stale-ticks", f"must be >= 1, got {self.stale_ticks}")
        if self.stale_timeout_s is not None and not (self.stale_timeout_s > 0):
            raise ConfigError("--stale-timeout", f"must be > 0 s, got {self.stale_timeout_s}")
        if not (self.heartbeat_timeout_s > 0):
            raise ConfigError("--heartbeat-timeout", f"must be > 0 s, got {self.heartbeat_timeout_s}")
        if self.stale_timeout_s is not None and self.stale_timeout_s < self.stale_ticks / self.rate_hz:
            raise ConfigError(
                "--stale-timeout",
                f"{self.stale_timeout_s} s is shorter than --stale-ticks {self.stale_ticks} at {self.rate_hz:g} Hz",
            )

        limits = self.envelope_limits  # validates the protection's options (ConfigError names them)
        if limits.enabled and limits.bank_rad <= self.bank_limit_rad:
            raise ConfigError("--max-bank", f"{math.degrees(limits.bank_rad):g} deg must exceed --bank-limit "
                              f"{math.degrees(self.bank_limit_rad):g} deg (the reference's own clip)")
        if self.servo_channel is not None and not (1 <= self.servo_channel <= 16):
            raise ConfigError("--servo-channel", f"must be 1..16 (SERVO_OUTPUT_RAW servo1..16), got {self.servo_channel}")
        if self.max_reengagements < 0:
            raise ConfigError("--max-reengagements", f"must be >= 0, got {self.max_reengagements}")
        if not (math.isfinite(self.duration_s) and self.duration_s >= 0):
            raise ConfigError("--duration", f"must be a number of seconds >= 0 (0: until stopped), got {self.duration_s:g}")
        if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s >= 0):
            raise ConfigError("--connect-timeout", f"must be >= 0 s, got {self.connect_timeout_s}")

    @property
    def envelope_limits(self) -> EnvelopeLimits:
        return EnvelopeLimits(
            enabled=self.envelope, bank_rad=self.max_bank_rad, roll_rate_rad_s=self.max_roll_rate_rad_s,
            wrong_way_s=self.wrong_way_s, saturation_s=self.saturation_s, excursion_ratio=self.max_excursion,
            servo_tolerance=self.servo_tolerance,
            servo_s=self.servo_s,
        )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def effective_stale_timeout_s(self) -> float:
        if self.stale_timeout_s is not None:
            return self.stale_timeout_s
        return 2.0 if self.clock is ClockKind.LOCKSTEP else 0.5

    @property
    def effective_preview_s(self) -> float:
        """The look-ahead on the reference [s]: ``preview_s``, or 20 s with a plan and 0 without."""
        if self.preview_s is not None:
            return self.preview_s
        return DEFAULT_PLAN_PREVIEW_S if self.reference_plan is not None and entry(self.controller).preview else 0.0

    def controller_spec(self) -> ControllerSpec:
        """The controller this configuration flies (kind, model, :meth:`controller_params`), validated."""
        return ControllerSpec(kind=self.controller, model=self.model, params=self.controller_params())

    def controller_params(self) -> dict[str, float]:
        """The controller's parameters: the ``--param`` overrides and what the flight tells it (the
        look-ahead; for plan, a step reference's size). Recorded with the flight (``controller_params``
        in ``companion.config``), so that a replay builds the same controller."""
        params = dict(self.params)
        if entry(self.controller).preview and self.effective_preview_s > 0.0:
            params["preview_s"] = self.effective_preview_s
        if self.controller == ControllerKind.PLAN:
            if self.reference == "step" and self.reference_plan is None and self.excitation is None:
                params.setdefault("amplitude_deg", round(abs(math.degrees(self.amplitude_rad)), 9))  # its step
            params.setdefault("bank_limit_deg", round(math.degrees(self.bank_limit_rad), 9))  # none settles past it
        return params

    def as_json_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["clock"] = self.clock.value
        d["controller"] = kind_name(self.controller)
        d["controller_params"] = self.controller_params()
        d["model"] = self.model_source or (self.model.value if isinstance(self.model, Model) else self.model.name)
        # a model file's roll transfer function itself, so the flight replays without the file
        d["model_tf"] = ({"name": self.model.name, "num": list(self.model.num), "den": list(self.model.den)}
                         if isinstance(self.model, RollModel) else None)
        d["excitation"] = self.excitation.as_dict() if self.excitation is not None else None
        d["output"] = self.output.value
        return d


def parse_params(items: list[str]) -> dict[str, float]:
    """``["kp=0.3", "L=50"]`` -> ``{"kp": 0.3, "L": 50.0}``; ConfigError naming ``--param`` otherwise."""
    out: dict[str, float] = {}
    for it in items:
        if "=" not in it:
            raise ConfigError("--param", f"expected NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            val = float(v)
        except ValueError:
            raise ConfigError("--param", f"{k}: {v!r} is not a number") from None
        if not math.isfinite(val):
            raise ConfigError("--param", f"{k}: must be finite, got {v}")
        out[k.strip()] = val
    return out
