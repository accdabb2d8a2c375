"""``companion``: fly an autopilot's roll axis with the thesis's PI / FFC loop over MAVLink."""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import signal
import sys
import textwrap
import threading

from companion.config import CompanionConfig, OutputKind, parse_params
from companion.config_file import config_argv, example_config, split_config
from companion.controller import build_controller
from companion.design.models import Model, RollModel
from companion.excitation import (
    DEFAULT_AMPLITUDE_DEG,
    DEFAULT_BAND_RAD_S,
    Excitation,
    ExcitationKind,
)
from companion.link import Link, serial_budget
from companion.loop import run
from companion.references import ReferencePlan, parse_plan
from companion.registry import (
    DEFAULT_KIND,
    ENTRIES,
    ControllerKind,
    controller_kind,
    entry,
    kind_name,
    kind_names,
)
from protocol.clock import ClockKind
from protocol.connection import DEFAULT_BAUD
from protocol.errors import ConfigError
from protocol.mavlink import dialect
from protocol.modelfile import ModelFile, is_model_path, parse_model_text
from protocol.process import die_with_parent_if_asked
from protocol.signing import load_key

__all__ = ["build_parser", "config_from_args", "main"]

def _controller_help() -> str:
    # One paragraph per registry entry: adding a kind adds its help.
    lines = [f"controller (default {DEFAULT_KIND.value} on thesis-roll and f16-lateral; for a model file its controller "
             f"= \"KIND\" (what tools identify validated it with), else {FILE_MODEL_DEFAULT.value}; designed for the model):"]
    for name, e in ENTRIES.items():
        text = textwrap.wrap(e.summary, 84)
        lines.append(f"  {name:<14} {text[0]}")
        lines.extend(f"  {'':<14} {t}" for t in text[1:])
    return "\n".join(lines) + "\n"


_EPILOG = """\
examples:
  companion --connect udpin:127.0.0.1:14550 --record flight.mcap
  companion --clock lockstep --controller pi --reference step --amplitude 30 --duration 60
  companion --connect /dev/serial/by-id/usb-ArduPilot_fmuv3-if00 --baud 921600 --engage-channel 7 --dry-run
  companion --config /etc/rollpilot/companion.toml --duration 0     # file first, command line wins

The companion engages only while the autopilot is in MANUAL (and, with --engage-channel, while
that RC channel is high), sends the aileron as RC_CHANNELS_OVERRIDE on RCMAP_ROLL (65535 on the
channels it does not drive) or as MANUAL_CONTROL y, and releases the channel on exit, Ctrl-C,
SIGTERM, a mode change away from MANUAL, the switch going low, or a stale or lost link.

What to set on an ArduPilot Plane (the handshake checks it and refuses, naming the parameter):
  4.6: SYSID_MYGCS = our --sysid (default 255)
  4.7: MAV_GCS_SYSID..MAV_GCS_SYSID_HI must include our --sysid; keep the ground station on its
       own id in that range, e.g. MAV_GCS_SYSID=245 MAV_GCS_SYSID_HI=255, GCS 255, --sysid 245
  both: RC_OPTIONS bit 1 clear, RC_OVERRIDE_TIME > 0 (3 s), SERIALn_PROTOCOL=2, SERIALn_BAUD=921
Heartbeats: the companion sends no HEARTBEAT (from a ground station id it would keep ArduPilot's
GCS failsafe, FS_GCS_ENABL, from seeing a lost ground station). Its overrides still count as
ground station traffic while it is engaged, so with FS_GCS_ENABL on use --gcs-timeout: the
companion then releases when the ground station's own heartbeats stop, and the GCS failsafe acts.

Exit status: 0 flight completed (or stopped by a signal), 2 bad option or config file (or --record
would replace a file), 3 no autopilot configured or engaged within --connect-timeout (a serial device
not there yet is waited for; a wrong signing key is named as a signature mismatch), 4 the envelope
protection (or --max-reengagements) released the channel at least once, 5 --duration passed since
the first engagement while not flying (failsafe, lost link; a failsafe recovered from before the end
still completes the flight), 6 the run ended refused:
the autopilot would ignore or drop our overrides (the message names the parameter and the fix).
The reason is printed and recorded.
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="companion",
        description="MAVLink roll-control companion: PI + feed-forward compensation over RC_CHANNELS_OVERRIDE, recorded to MCAP.\n\n"
        + _controller_help(),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", metavar="PATH", default=None,
                   help="read options from a TOML file (keys: the long option names without '--'); "
                        "the command line wins; unknown keys are an error (see --print-config)")
    p.add_argument("--print-config", action="store_true",
                   help="print a commented TOML file with every key and its default, and exit")
    g = p.add_argument_group("link")
    g.add_argument("--connect", default="udpin:127.0.0.1:14550",
                   help="connection string: udpin:HOST:PORT (default udpin:127.0.0.1:14550), "
                        "udpout:HOST:PORT, tcp:HOST:PORT, or a serial device by any path "
                        "(/dev/ttyACM0, /dev/serial/by-id/..., a pty) with --baud or as DEVICE,BAUD; "
                        "a serial device that disappears is reopened every 0.5 s")
    g.add_argument("--baud", type=int, default=None,
                   help=f"serial baud rate (default {DEFAULT_BAUD}, as the plant; a companion port is "
                        "usually 921600 with SERIALn_BAUD=921); a warning says when the loop does not fit")
    g.add_argument("--flow-control", action="store_true",
                   help="serial: RTS/CTS hardware flow control (set BRD_SERn_RTSCTS=1 on the autopilot too)")
    g.add_argument("--sysid", type=int, default=255, help="our MAVLink system id; ArduPilot takes overrides only from a ground station id "
                        "(4.6: SYSID_MYGCS; 4.7: MAV_GCS_SYSID..MAV_GCS_SYSID_HI), which the handshake checks "
                        "(default 255)")
    g.add_argument("--compid", type=int, default=191, help="our component id (default 191, onboard computer)")
    g.add_argument("--target-sysid", type=int, default=None, help="the autopilot's system id (default: the first autopilot heard)")
    g.add_argument("--connect-timeout", type=float, default=0.0, metavar="S",
                   help="give up (exit 3) if no autopilot is configured and engaged within S seconds "
                        "(default 0: wait forever)")
    g = p.add_argument_group("loop")
    g.add_argument("--clock", choices=[c.value for c in ClockKind], default="realtime",
                   help="realtime: fixed-rate deadline loop on the monotonic clock (default); "
                        "lockstep: one tick per new ATTITUDE, pairs with 'plantsim --clock lockstep'")
    g.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="loop rate (default 50 Hz; also requested from the autopilot for ATTITUDE)")
    g.add_argument("--controller", choices=kind_names(), default=None,
                   help=f"see above (default {DEFAULT_KIND.value}; for a --model file its controller = \"KIND\", else "
                        f"{FILE_MODEL_DEFAULT.value}; designed for the model)")
    g.add_argument("--no-phase-lock", action="store_true",
                   help="realtime: keep the schedule's phase fixed; by default it is moved (at the commanded "
                        "rate) so that each tick starts about 1 ms after the autopilot's ATTITUDE arrives, "
                        "cutting the sense-to-send latency from up to a period to about a millisecond")
    g.add_argument("--model", default=Model.THESIS_ROLL.value, metavar="MODEL",
                   help="aircraft model the controller is designed for: thesis-roll (default), f16-lateral, or "
                   "a PATH.toml model file (e.g. from 'python -m tools identify'), for which pi and pi-ffc are "
                   "designed at start-up by the PI rule that reproduces pidtune on thesis-roll (printed)")
    g.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="controller parameter, repeatable (e.g. --param L=50 --param kp=0.2)")
    g.add_argument("--aileron-limit", type=float, default=21.5, metavar="DEG", help="aileron deflection limit (default 21.5 deg, thesis Table 2.1.2)")
    g = p.add_argument_group("reference")
    ref = g.add_mutually_exclusive_group()
    ref.add_argument("--reference", choices=["step", "ramp", "sine", "square", "complex"], default="step",
                     help="reference shape, starting 1 s after engage (default step)")
    ref.add_argument("--reference-file", metavar="PLAN.csv", default=None,
                     help="a planned manoeuvre instead of --reference: CSV with the header time_s,roll_deg "
                          "(time since engage), linear between rows, two rows with the same time make a step; "
                          "plan and ff-2dof look --preview seconds ahead on it and pre-act")
    g.add_argument("--preview", type=float, default=None, metavar="S",
                   help="plan, ff-2dof: read the reference S seconds ahead and start the aileron that early (the "
                        "right-half-plane zero's cost falls from ~8 %% to ~0.3 %% of a 30 deg step with 20 s); "
                        "default 20 s with --reference-file, 0 (causal) otherwise")
    g.add_argument("--amplitude", type=float, default=None, metavar="DEG",
                   help="reference amplitude (default 30 deg); with --excite the excitation's aileron amplitude about trim (default 2 deg)")
    g.add_argument("--bank-limit", type=float, default=45.0, metavar="DEG", help="reference is clipped to +-this (default 45 deg)")
    g.add_argument("--duration", type=float, default=120.0, metavar="S",
                   help="seconds to fly after the first engagement, then release and exit (default 120; 0 = until "
                        "stopped). Also bounds the run: S seconds after the first engagement (failsafes, releases "
                        "and re-engagements included) the companion exits whatever its state, status 5 if the "
                        "flight did not complete")
    g = p.add_argument_group("excitation (system identification: python -m tools identify FLIGHT.mcap)")
    g.add_argument("--excite", choices=[k.value for k in ExcitationKind], default=None,
                   help="fly an open-loop aileron signal about the trim aileron instead of the controller, from "
                   "1 s after engaging until --duration: doublet, 3211 (3-2-1-1) or chirp (log sweep over --band); "
                   "MANUAL only, the same limits and releases; the bank limit ends it; recorded in companion/control")
    g.add_argument("--unit-time", type=float, default=None, metavar="S",
                   help="doublet / 3211 unit time (default chosen for the band: 1.6 s doublet, 1.2 s 3211)")
    g.add_argument("--band", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="identification band [rad/s]: the chirp's sweep and what the unit time is chosen for "
                   "(default 0.2 5)")
    g = p.add_argument_group("safety")
    g.add_argument("--stale-ticks", type=int, default=3, help="ticks without a new ATTITUDE before a tick counts as stale (default 3); the last command is held")
    g.add_argument("--stale-timeout", type=float, default=None, metavar="S",
                   help="no ATTITUDE for S seconds: release and fail safe (default 0.5 s realtime, 2 s lockstep)")
    g.add_argument("--heartbeat-timeout", type=float, default=3.0, metavar="S", help="autopilot heartbeat loss: release and fail safe (default 3 s)")
    g.add_argument("--max-reengagements", type=int, default=3, metavar="N",
                   help="automatic re-engagements after link failsafes allowed per explicit engagement; one more "
                        "failsafe releases for good, as a protection trip (default 3)")
    g = p.add_argument_group(
        "envelope protection (on by default; any breach releases the aileron at once, records why, and does not "
        "re-engage until the autopilot leaves MANUAL and comes back; the run then exits with status 4)")
    g.add_argument("--no-envelope", action="store_true",
                   help="fly without protection (bench experiments only: the limits are still measured and reported)")
    g.add_argument("--max-bank", type=float, default=60.0, metavar="DEG",
                   help="release if the MEASURED roll (ATTITUDE) exceeds +-DEG (default 60; must exceed --bank-limit)")
    g.add_argument("--max-roll-rate", type=float, default=90.0, metavar="DEG_S",
                   help="release if the measured roll rate exceeds +-DEG_S deg/s (default 90)")
    g.add_argument("--wrong-way-time", type=float, default=2.0, metavar="S",
                   help="release if the tracking error has grown for S seconds while the aileron pushed it the wrong "
                        "way (by the sign of the model's DC gain; a wrong-sign gain). The thesis plant's own wrong-way "
                        "start (non-minimum phase) has the aileron pushing the RIGHT way and never counts (default 2 s; "
                        "the longest nominal push is 0.68 s, ff-2dof)")
    g.add_argument("--saturation-time", type=float, default=5.0, metavar="S",
                   help="release if the aileron stays at its limit for S seconds without a break (default 5 s)")
    g.add_argument("--max-excursion", type=float, default=100.0, metavar="PCT",
                   help="release if the roll runs away from the reference by more than PCT %% of the error it had to "
                        "correct (a plant unlike the model). Every shipped controller's non-minimum-phase start "
                        "runs 30-55 %% of the step the wrong way (default 100)")
    g.add_argument("--servo-tolerance", type=float, default=10.0, metavar="PCT",
                   help="SERVO_OUTPUT_RAW check: the surface may be this far (percent of half throw; 10 %% = 40 us on "
                        "1100/1500/1900) outside our commands of the last 0.5 s ... (default 10)")
    g.add_argument("--servo-time", type=float, default=1.0, metavar="S",
                   help="... for at most S seconds before we release: another controller, RC_OPTIONS ignoring "
                        "overrides, a mixing or reversal surprise (default 1 s)")
    g.add_argument("--servo-channel", type=int, default=None, metavar="N",
                   help="SERVO_OUTPUT_RAW output that drives the aileron (default: the RCMAP_ROLL channel number)")
    g = p.add_argument_group("aircraft and pilot")
    g.add_argument("--output", choices=[o.value for o in OutputKind], default=OutputKind.RC_OVERRIDE.value,
                   help="how the aileron reaches the autopilot: rc-override (RC_CHANNELS_OVERRIDE on "
                        "RCMAP_ROLL, default) or manual-control (MANUAL_CONTROL y in -1000..1000, which "
                        "ArduPlane maps onto the roll channel through the same override path; x, z and r "
                        "are sent as 'no input' so pitch, throttle and rudder stay with the pilot)")
    g.add_argument("--engage-channel", type=int, default=None, metavar="N",
                   help="pilot consent: engage only while RC channel N (from RC_CHANNELS, requested at "
                        "20 Hz) is above --engage-threshold; release the moment it drops (default: none, "
                        "MANUAL alone)")
    g.add_argument("--engage-threshold", type=int, default=1800, metavar="PWM",
                   help="PWM above which --engage-channel counts as high (default 1800 us)")
    g.add_argument("--dry-run", action="store_true",
                   help="shadow mode: the whole loop runs and records what it would send "
                        "(companion/control with dry_run true), and no override reaches the aircraft; "
                        "fly this first, with the pilot flying, then 'python -m tools analyze' compares "
                        "the shadow aileron with the servo")
    g.add_argument("--gcs-timeout", type=float, default=0.0, metavar="S",
                   help="watch the ground station's own HEARTBEATs (MAV_TYPE_GCS, forwarded to us by "
                        "the router or autopilot): once seen, silence for S seconds releases the aileron "
                        "and blocks engaging until it is back, so the autopilot's GCS failsafe is not "
                        "hidden by our overrides (default 0: off)")
    g = p.add_argument_group("signing (MAVLink 2)")
    g.add_argument("--signing-key-file", metavar="PATH", default=None,
                   help="sign everything we send with the key in PATH (first line: 64 hex digits, or a passphrase "
                        "hashed with SHA-256 as MAVProxy's 'signing setup' does)")
    g.add_argument("--signing-key-env", metavar="VAR", default=None,
                   help="as --signing-key-file, the key taken from environment variable VAR (keys are never "
                        "taken on the command line, where the process list would show them)")
    g.add_argument("--require-signing", action="store_true",
                   help="drop unsigned, badly signed and replayed input (counted) instead of accepting it")
    g = p.add_argument_group("output")
    g.add_argument("--record", metavar="PATH", default=None,
                   help="write every frame and every tick to this MCAP file; an existing file is never replaced "
                        "unless --overwrite (exit 2)")
    g.add_argument("--overwrite", action="store_true", help="let --record replace an existing file")
    g.add_argument("--live", metavar="[HOST:]PORT", default=None,
                   help="serve what is recorded, as it is written, to Foxglove over its WebSocket protocol "
                        "(Open connection > Foxglove WebSocket > ws://127.0.0.1:PORT); bound to 127.0.0.1 unless "
                        "a HOST is given (0.0.0.0: every interface; the protocol has no authentication); port 0 "
                        "picks a free one. Needs --record and foxglove-sdk (pip install 'rollpilot[live]'). "
                        "A slow or stalled viewer loses messages (counted), never the loop's time")
    g.add_argument("--record-max-mb", type=float, default=0.0, metavar="MB",
                   help="stop recording (not flying) when the file reaches MB megabytes (default 0: no cap)")
    g.add_argument("--json", action="store_true", help="print the run summary as JSON on stdout")
    g.add_argument("--quiet", action="store_true", help="no progress or event lines on stderr")
    return p


FILE_MODEL_DEFAULT = ControllerKind.PLAN
"""What a model file without a ``controller`` key flies without --controller: plan, the default, which
needs no table (ff-2dof's feed-forward is for thesis-roll only); on the model as written it settles
a minimum-phase roll loop in 1.3-1.4x the actuator-limited minimum time with no overshoot (pi-ffc:
5.8x, 24 % overshoot) and the bench's right-half-plane file in 3.96 s (pi-ffc: 43.9 s); ``make
bench-plan``. A file ``tools identify`` wrote names the kind it validated instead."""
FILE_MODEL_FALLBACK = ControllerKind.PI_FFC
"""... and what it flies when plan cannot plan for the model (said on stderr)."""
F16_DEFAULT = DEFAULT_KIND
"""What f16-lateral flies without --controller: plan, the default, settles its steps within 1.3-2.8x
the actuator-limited minimum time (``make bench-plan``)."""


def _controller(value: str | None, model: str, mf: ModelFile | None = None) -> str:
    """The kind flown: ``--controller``, else the model file's ``controller`` (the kind ``tools identify``
    validated the model with), else the default for the model (``mf``: the file, read already)."""
    if value is not None:
        return controller_kind(value)
    if is_model_path(model):
        asked = _file_controller(model, mf)
        return controller_kind(asked) if asked is not None else FILE_MODEL_DEFAULT
    return F16_DEFAULT if model == Model.F16_LATERAL.value else DEFAULT_KIND


def _model_text(path: str) -> str:
    """A ``--model`` file's text (ConfigError naming the option and the file if it cannot be read)."""
    try:
        with open(path, encoding="utf-8") as f:
            return f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--model", f"cannot read model file {path!r}: {getattr(exc, 'strerror', None) or exc}") from None


def _read_model_file(path: str) -> ModelFile:
    """A ``--model`` file, read and checked (ConfigError naming the option, the file and what is wrong)."""
    return parse_model_text(_model_text(path), source=path)


def _file_controller(path: str, mf: ModelFile | None = None) -> str | None:
    """A model file's ``controller`` (checked against the registry), None without one or unreadable
    (the model's own reading says why); ``mf``: the file, read already."""
    if mf is None:
        try:
            text = _model_text(path)
        except ConfigError:
            return None
        mf = parse_model_text(text, source=path)
    asked = mf.controller
    if asked is not None:
        try:
            controller_kind(asked)
        except ConfigError:
            raise ConfigError("--model", f"{path}: controller = {asked!r} is not a controller kind; known: "
                              + ", ".join(kind_names())) from None
    return asked


def _model(value: str, mf: ModelFile | None = None) -> Model | RollModel:
    if not is_model_path(value):
        try:
            return Model(value)
        except ValueError:
            known = ", ".join(m.value for m in Model)
            raise ConfigError("--model", f"unknown model {value!r}; known: {known}, or a PATH.toml model file") from None
    if mf is None:
        mf = _read_model_file(value)
    num, den = mf.roll_tf()
    return RollModel(f"{mf.name} ({value})", num, den)


def _excitation(args: argparse.Namespace) -> Excitation | None:
    if args.excite is None:
        for opt, v in (("--unit-time", args.unit_time), ("--band", args.band)):
            if v is not None:
                raise ConfigError(opt, "only with --excite")
        return None
    if not args.duration > 1.0:
        raise ConfigError("--duration", f"an excitation needs a --duration beyond its 1 s start, got {args.duration:g}")
    band = tuple(args.band) if args.band is not None else DEFAULT_BAND_RAD_S
    amplitude = DEFAULT_AMPLITUDE_DEG if args.amplitude is None else args.amplitude
    return Excitation(args.excite, amplitude, duration_s=args.duration - 1.0, unit_time_s=args.unit_time,
                      band_rad_s=band)


def _load_plan(path: str | None, bank_limit_rad: float) -> ReferencePlan | None:
    """Read and check a --reference-file (ConfigError naming the option, the file and the line)."""
    if path is None:
        return None

    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--reference-file", f"cannot read {path!r}: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_plan(text, bank_limit_rad=bank_limit_rad, source=path)


def config_from_args(args: argparse.Namespace, model_file: ModelFile | None = None) -> CompanionConfig:
    """The configuration ``args`` ask for (``model_file``: the ``--model`` file, read already; read here
    once if it is a file and not given)."""
    mf = model_file
    if mf is None and is_model_path(args.model):
        mf = _read_model_file(args.model)
    return CompanionConfig(
        connect=args.connect,
        baud=args.baud,
        sysid=args.sysid,
        compid=args.compid,
        target_sysid=args.target_sysid,
        rate_hz=args.rate,
        clock=ClockKind(args.clock),
        controller=_controller(args.controller, args.model, mf),
        model=_model(args.model, mf),
        model_source=args.model if mf is not None else None,
        reference_airspeed_m_s=mf.airspeed_m_s if mf is not None else None,
        params=parse_params(args.param),
        reference=args.reference,
        reference_plan=_load_plan(args.reference_file, math.radians(args.bank_limit)),
        preview_s=args.preview,
        amplitude_rad=math.radians(30.0 if args.amplitude is None or args.excite else args.amplitude),
        excitation=_excitation(args),
        bank_limit_rad=math.radians(args.bank_limit),
        aileron_limit_rad=math.radians(args.aileron_limit),
        duration_s=args.duration,
        heartbeat_timeout_s=args.heartbeat_timeout,
        stale_ticks=args.stale_ticks,
        stale_timeout_s=args.stale_timeout,
        connect_timeout_s=args.connect_timeout,
        phase_lock=not args.no_phase_lock,
        record=args.record,
        record_max_bytes=int(args.record_max_mb * 1e6),
        live=args.live,
        signing_key_file=args.signing_key_file,
        signing_key_env=args.signing_key_env,
        require_signing=args.require_signing,
        envelope=not args.no_envelope,
        max_bank_rad=math.radians(args.max_bank),
        max_roll_rate_rad_s=math.radians(args.max_roll_rate),
        wrong_way_s=args.wrong_way_time,
        saturation_s=args.saturation_time,
        max_excursion=args.max_excursion / 100.0,
        servo_tolerance=args.servo_tolerance / 100.0,
        servo_s=args.servo_time,
        servo_channel=args.servo_channel,
        max_reengagements=args.max_reengagements,
        overwrite=args.overwrite,
        flow_control=args.flow_control,
        output=OutputKind(args.output),
        engage_channel=args.engage_channel,
        engage_threshold_pwm=args.engage_threshold,
        dry_run=args.dry_run,
        gcs_timeout_s=args.gcs_timeout,
        config_file=args.config,
    )


def _budget_warnings(config: CompanionConfig, link: Link) -> list[str]:

    uplink = (dialect.MAVLINK_MSG_ID_MANUAL_CONTROL if config.output is OutputKind.MANUAL_CONTROL
              else dialect.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE)
    return serial_budget(link.connection, config.rate_hz, uplink_msg_id=uplink,
                         rc_channels_hz=20.0 if config.engage_channel else 0.0, signed=link.codec.signing)


def _print_summary(summary: dict) -> None:
    t = summary["timing"]
    p = summary["pilot"]
    print(f"companion: {summary['reason']} (final mode {summary['final_mode']})")
    print(f"  ticks {p['ticks']}, controller steps {p['controller_steps']}, held {p['held_ticks']}, "
          f"engagements {p['engagements']}, stale events {p['stale_events']}")
    for key in ("period_error", "latency", "tick_cost"):
        s = t[key]
        if s.get("n"):
            print(f"  {key.replace('_', ' ')}: p50 {s['p50_us']:.1f} us, p99 {s['p99_us']:.1f} us, max {s['max_us']:.1f} us (n={s['n']})")
    print(f"  missed deadlines {t['missed_deadlines']}")
    env = summary.get("envelope") or {}
    for b in env.get("breaches", []):
        print(f"  PROTECTION released the aileron ({b['check']}): {b['reason']}")
    if p.get("attitude_invalid"):
        print(f"  wild ATTITUDE values (non-finite or out of range, treated as missing): {p['attitude_invalid']}")
    pk = env.get("peaks")
    if pk:
        print(f"  envelope peaks: |roll| {pk['max_abs_roll_deg']:.1f} deg, |rate| {pk['max_abs_rate_deg_s']:.1f} deg/s, "
              f"wrong-way run {pk['worst_excursion_ratio'] * 100:.0f} %, saturated {pk['longest_saturation_s']:.1f} s")
    mc = summary.get("model_check")
    if mc:
        print(f"  model check: worst |roll - prediction| {mc['max_abs_error_deg']:.1f} deg, "
              f"{'no report' if not mc['reports'] else 'REPORTED: the aircraft did not follow the model'}; "
              f"the design settles in {mc['expected_settling_s']:.1f} s on its model, tracking limit "
              f"{mc['tracking_s']:.1f} s")
    link = summary["link"]
    print(f"  link: {link['frames_ok']} frames in, {link['frames_out']} out, {link['rejected']} rejected")
    q = summary.get("link_quality")
    if q:
        from companion.link_quality import describe

        print(f"  link quality: {describe(q)}")
    if p.get("attitude_late"):
        print(f"  late ATTITUDE (older than one already used, ignored): {p['attitude_late']}")
    rec = summary.get("recorder")
    if rec:
        line = f"  recording: {rec['written']} messages, {rec['dropped']} dropped"
        line += f" in {rec['path']}" if rec.get("path") else ""
        if rec.get("error"):
            line += f"; stopped early ({rec['error']}); the file is readable up to there: 'python -m tools recover'"
        print(line)
        lv = rec.get("live")
        if lv:
            print(f"  live view {rec.get('live_url')}: {lv['clients']} viewer(s), {lv['logged']} messages served, "
                  f"{lv['offered']} while subscribed, {lv['overflows']} viewer queue overflow(s) (oldest dropped)")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse ``argv`` with the ``--config`` file's options placed first (the command line wins).

    Raises
    ------
    ConfigError
        For a config file that cannot be read, is not TOML, or has an unknown key.
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    path, rest = split_config(argv)
    words = config_argv(path, parser) if path is not None else []
    args = parser.parse_args(words + rest)
    args.config = path
    return args


def main(argv: list[str] | None = None) -> int:
    die_with_parent_if_asked()  # started by tools sitl: never fly on for a tool that died
    try:
        args = parse_args(argv)
    except ConfigError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    if args.print_config:
        print(example_config(build_parser()), end="")
        return 0
    try:
        mf = _read_model_file(args.model) if is_model_path(args.model) else None
        config = config_from_args(args, mf)
        # the kind a model file names (None: none named, or no file), for the fallback and the log
        file_kind = _file_controller(args.model, mf) if mf is not None else None

        key = load_key(file=config.signing_key_file, env=config.signing_key_env)
        if config.require_signing and key is None:
            raise ConfigError("--require-signing", "needs a key: --signing-key-file or --signing-key-env")
        link = Link(config.connect, config.sysid, config.compid, config.baud, flow_control=config.flow_control)
        if key is not None:
            link.setup_signing(key, require_signed_input=config.require_signing)
            del key
    except ConfigError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    # built once, here, and flown by run(): a bad parameter fails before a frame is sent or read. The
    # link is open already, so the autopilot's first frames wait in its buffer meanwhile, instead of
    # the autopilot (or a test's plant) waiting for it to open while a planner's solver process starts
    # (plan: about 0.5 s)
    try:
        try:
            controller = build_controller(config.controller_spec(), config.period_s,
                                          u_limit_rad=config.aileron_limit_rad)
        except ConfigError as exc:
            defaulted = (args.controller is None and config.controller is FILE_MODEL_DEFAULT
                         and is_model_path(args.model) and file_kind is None)
            if not defaulted:
                raise
            print(f"companion: warning: {exc}; flying {FILE_MODEL_FALLBACK.value} for the model file instead",
                  file=sys.stderr, flush=True)
            config = dataclasses.replace(config, controller=FILE_MODEL_FALLBACK)
            controller = build_controller(config.controller_spec(), config.period_s,
                                          u_limit_rad=config.aileron_limit_rad)
    except ConfigError as exc:
        link.close()
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    if config.record:
        try:
            # claim the name atomically ("x": fails if it exists), so a previous flight is never replaced
            open(config.record, "ab" if config.overwrite else "xb").close()
        except FileExistsError:
            print(f"companion: error: --record: {config.record!r} already exists (a previous flight?); "
                  "choose another name or add --overwrite", file=sys.stderr)
            link.close()
            return 2
        except OSError as exc:
            print(f"companion: error: --record: cannot write {config.record!r}: {exc.strerror}", file=sys.stderr)
            link.close()
            return 2


    stop = threading.Event()

    def _on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGHUP, _on_signal)
    log = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    for line in _budget_warnings(config, link):
        print(f"companion: warning: {line}", file=sys.stderr, flush=True)  # even with --quiet
    if not args.quiet:
        model_name = config.model.value if isinstance(config.model, Model) else config.model.name
        log(f"companion: {kind_name(config.controller)} on {model_name}, {config.clock.value} "
            f"{config.rate_hz:g} Hz, {config.connect}")
        if isinstance(config.model, RollModel) and args.controller is None and config.excitation is None:
            if file_kind is not None:
                log(f"companion: {kind_name(config.controller)}: the model file's controller key (tools identify "
                    "writes the kind it validated)")
            else:
                log(f"companion: {kind_name(config.controller)}: the default (the model file names no controller)")
        design = entry(config.controller).design
        if isinstance(config.model, RollModel) and config.excitation is None and design is not None:
            _v, text = design(config.model)
            log(f"companion: designed for {config.model.name}: {text}"
                + (" (--param overrides where given)" if config.params else ""))
        if config.excitation is not None:
            log(f"companion: excitation in place of the controller: {config.excitation.describe()}, "
                "from 1 s after engaging, about the trim aileron")
    # what start-up built (modules, the dialect, the design) is never scanned again: a full
    # collection over it costs about 8 ms, a missed 250 Hz deadline when one falls in flight. Frozen
    # as it is, start-up's few hundred unreachable objects with it (their memory is kept): a
    # collection first would cost 20-25 ms of CPU to free them, a percent of a 120 s lockstep flight
    gc.freeze()
    try:
        result = run(config, stop=stop, log=log, link=link, controller=controller)
    except ConfigError as exc:  # the live server could not start (the port is taken, no foxglove-sdk)
        print(f"companion: error: {exc}", file=sys.stderr)
        link.close()
        return 2
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    elif not args.quiet:
        _print_summary(summary)
    return result.exit_code


if __name__ == "__main__":
    sys.exit(main())
