"""``plantsim``: run the simulated ArduPilot Plane on a MAVLink connection."""

from __future__ import annotations

import argparse
import gc
import math
import signal
import sys
from collections.abc import Callable, Sequence
from typing import TypedDict

from plantsim.dynamics import SimulationConfig
from plantsim.failsafe import ReceiverWindow, StickChange
from plantsim.link import DEFAULT_CONNECT, LinkFaults
from plantsim.models import ModelKind, plant_model
from plantsim.pacing import DEFAULT_RESEND_AFTER_S
from plantsim.server import ServerConfig, run
from protocol.clock import ClockKind
from protocol.connection import DEFAULT_BAUD, MAX_BAUD, MIN_BAUD
from protocol.errors import ConfigError
from protocol.params import DEFAULT_FIRMWARE, Firmware
from protocol.process import die_with_parent_if_asked
from protocol.signing import load_key

__all__ = ["build_parser", "config_from_args", "main", "add_link_fault_options", "link_faults_from_args"]

_DESCRIPTION = """\
A software-in-the-loop fixed-wing plant that behaves like an ArduPilot Plane over MAVLink 2:
system 1 component 1, HEARTBEAT at 1 Hz (armed, MANUAL; at once to a new peer and on a mode
change), ATTITUDE at 50 Hz, SERVO_OUTPUT_RAW at 10 Hz, RC_CHANNELS at 4 Hz, SYS_STATUS and SYSTEM_TIME at 1 Hz
(MAV_CMD_SET_MESSAGE_INTERVAL changes them). RC_CHANNELS_OVERRIDE and MANUAL_CONTROL from the
ground station id (4.7: MAV_GCS_SYSID..MAV_GCS_SYSID_HI, 4.6: SYSID_MYGCS) drive the aileron
(RCMAP_ROLL, RCn_MIN/TRIM/MAX/REVERSED; RC_OPTIONS bit 1 ignores them; RC_OVERRIDE_TIME times them
out). Parameters over PARAM_REQUEST_*/PARAM_SET; modes MANUAL, FBWA, FBWB, CIRCLE, RTL. A simulated
RC receiver (sticks centred) and ground station are present unless removed, and ArduPlane's RC and
GCS failsafe chain (FS_SHORT_ACTN/TIMEOUT, FS_LONG_ACTN/TIMEOUT, FS_GCS_ENABL, THR_FAILSAFE) runs.
"""

_EPILOG = """\
clocks:
  realtime   simulated time follows the wall clock (1 ms internal steps); streams go out on
             their intervals; RC override timeout (RC_OVERRIDE_TIME) on the simulated clock,
             which here is the wall clock.
  lockstep   the plant sends ATTITUDE for t=0, then waits: the first RC_CHANNELS_OVERRIDE it
             accepts after each ATTITUDE advances exactly one --period and the ATTITUDE for the
             new state goes out (time_boot_ms + period), with the other streams that fell due in
             simulated time. After --resend-after (0.5 s) of wall-clock silence the latest
             ATTITUDE is sent again, unchanged, and again after as long; it grants no second step.
             HEARTBEAT stays on the wall clock; override timeout on simulated time.

failsafes (simulated time; ArduPlane's radio.cpp/system.cpp):
  no receiver frame and no new override for 1 s, or the throttle channel at or below THR_FS_VALUE
  (950; a companion that overrides only the roll channel without a receiver has throttle 0) makes
  RC failsafe active (sticks read trim, overrides do nothing); 0.2 s later "Throttle failsafe on";
  short failsafe (FS_SHORT_ACTN 0/1: CIRCLE) at once on 4.6, after FS_SHORT_TIMEOUT (1.5 s) on 4.7;
  long failsafe (RTL, overrides cleared) after FS_LONG_TIMEOUT (5 s). With FS_GCS_ENABL=1, a ground
  station seen once and then silent for FS_LONG_TIMEOUT gives the GCS failsafe (RTL). HEARTBEAT,
  RC_CHANNELS_OVERRIDE and MANUAL_CONTROL from a GCS id count as the ground station.

serial: --connect DEVICE --baud N, or DEVICE,N (any path: /dev/ttyACM0, /dev/serial/by-id/...,
  a pty); a device that disappears is reopened every 0.5 s while the simulation runs on.

exit status: 0 on --max-time, SIGINT or SIGTERM; 1 when a tcp: peer closes the connection;
2 for bad options (bad connection string, port in use). A one-line summary goes to stderr at
exit (steps, simulated and wall time, frames in/out, rejected input, overrides, resends).
"""


def _positive_float(option: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option}: {text!r} is not a number") from None
        if not (math.isfinite(v) and v > 0.0):
            raise argparse.ArgumentTypeError(f"{option}: must be a positive number, got {text!r}")
        return v

    return parse


def _nonnegative_float(option: str, most: float = math.inf) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option}: {text!r} is not a number") from None
        if not (math.isfinite(v) and v >= 0.0):
            raise argparse.ArgumentTypeError(f"{option}: must be a number >= 0, got {text!r}")
        if v > most:
            raise argparse.ArgumentTypeError(f"{option}: must be at most {most:g}, got {text!r}")
        return v

    return parse


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed: {text!r} is not an integer") from None
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"--seed: must be in [0, 2**63), got {text}")
    return v


def _window(option: str) -> Callable[[str], ReceiverWindow]:
    def parse(text: str) -> ReceiverWindow:
        start_s, sep, end_s = text.partition(":")
        try:
            start = float(start_s)
            end = float(end_s) if sep and end_s else None
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{option}: {text!r} is not START[:END] in simulated seconds"
            ) from None
        if not (math.isfinite(start) and start >= 0.0) or (
            end is not None and not (math.isfinite(end) and end > start)
        ):
            raise argparse.ArgumentTypeError(f"{option}: need 0 <= START < END, got {text!r}")
        return ReceiverWindow(start, end)

    return parse


def _stick(text: str) -> StickChange:
    chan_s, sep, rest = text.partition("=")
    pwm_s, sep2, time_s = rest.partition("@")
    try:
        ch, pwm, t = int(chan_s), int(pwm_s), float(time_s) if sep2 else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--rc-channel: expected N=PWM@T (channel, microseconds, simulated seconds), got {text!r}"
        ) from None
    if not sep or not 1 <= ch <= 16 or not 800 <= pwm <= 2200 or not (math.isfinite(t) and t >= 0):
        raise argparse.ArgumentTypeError(
            f"--rc-channel: need channel 1..16, PWM 800..2200 us, T >= 0 s; got {text!r}"
        )
    return StickChange(ch, pwm, t)


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    name = name.strip().upper()
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or not name or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"--param: expected NAME=VALUE (a number), got {text!r}")
    return name, v


def _baud(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--baud: {text!r} is not a whole number") from None
    if not MIN_BAUD <= v <= MAX_BAUD:
        raise argparse.ArgumentTypeError(f"--baud: {v} outside {MIN_BAUD}-{MAX_BAUD}")
    return v


def add_autopilot_options(p: argparse.ArgumentParser) -> None:
    """The options for the ArduPilot version, parameters, failsafe sources and serial baud rate."""
    g = p.add_argument_group("autopilot")
    g.add_argument(
        "--baud",
        type=_baud,
        default=None,
        metavar="N",
        help=f"serial baud rate for --connect DEVICE (or write DEVICE,N) (default: {DEFAULT_BAUD}, "
        "as the companion; a warning says when the streams do not fit)",
    )
    g.add_argument(
        "--firmware",
        choices=[f.value for f in Firmware],
        default=DEFAULT_FIRMWARE.value,
        help="ArduPilot Plane version whose parameter names and rules the plant presents: 4.6 "
        "(SYSID_MYGCS, SYSID_THISMAV; short failsafe as soon as RC failsafe is set) or 4.7 "
        "(MAV_GCS_SYSID with MAV_GCS_SYSID_HI, MAV_SYSID; short failsafe after FS_SHORT_TIMEOUT) "
        "(default: %(default)s)",
    )
    g.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start value of a parameter of that firmware, e.g. --param RC_OPTIONS=2 "
        "--param FS_GCS_ENABL=1 (repeatable; an unknown name or a value out of range is an error)",
    )
    g.add_argument(
        "--no-rc-receiver",
        action="store_true",
        help="no RC receiver: only overrides feed the RC channels (RC failsafe unless the "
        "throttle channel is overridden too)",
    )
    g.add_argument(
        "--rc-lost",
        type=_window("--rc-lost"),
        action="append",
        default=[],
        metavar="START[:END]",
        help="the receiver delivers nothing from START to END simulated seconds (END omitted: "
        "for good) (repeatable)",
    )
    g.add_argument(
        "--rc-channel",
        type=_stick,
        action="append",
        default=[],
        metavar="N=PWM@T",
        help="the receiver's channel N reads PWM [us] from simulated second T on (@T omitted: from "
        "the start), e.g. --rc-channel 7=1900@2 --rc-channel 7=1100@6 moves an engage switch up "
        "at 2 s and down at 6 s; channels read their trim until moved; RC_CHANNELS (4 Hz, "
        "SET_MESSAGE_INTERVAL 65 changes it) reports what every channel reads (repeatable)",
    )
    g.add_argument(
        "--no-gcs",
        action="store_true",
        help="no simulated ground station: only HEARTBEAT/overrides from a GCS id count for the "
        "GCS failsafe (FS_GCS_ENABL)",
    )
    g.add_argument(
        "--gcs-lost",
        type=_window("--gcs-lost"),
        action="append",
        default=[],
        metavar="START[:END]",
        help="the simulated ground station is silent from START to END simulated seconds",
    )


def _probability(option: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        t = text.strip()
        pct = t.endswith("%")
        try:
            v = float(t[:-1] if pct else t) / (100.0 if pct else 1.0)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{option}: {text!r} is not a probability (0.1 or 10%)"
            ) from None
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise argparse.ArgumentTypeError(f"{option}: must be in [0, 1] (or 0-100%), got {text!r}")
        return v

    return parse


def add_link_fault_options(p: argparse.ArgumentParser) -> None:
    """``--link-loss``, ``--link-delay-ms``, ``--link-jitter-ms``, ``--link-duplicate``, ``--link-corrupt``."""
    g = p.add_argument_group(
        "link faults",
        "an imperfect link, applied by the plant to every frame in each direction (in and out), "
        "seeded by --seed; delays on the wall clock under either --clock. In lockstep a lost "
        "ATTITUDE or override is answered by a resend of the ATTITUDE after four times the worst delay "
        "plus 30 ms, so the simulation never waits long for a frame that will not come",
    )
    g.add_argument("--link-loss", type=_probability("--link-loss"), default=0.0, metavar="P",
                   help="probability that a frame is lost, e.g. 0.1 or 10%% (default: 0)")
    g.add_argument("--link-delay-ms", type=_nonnegative_float("--link-delay-ms"), default=0.0,
                   metavar="D", help="one-way delay [ms] of every frame (default: 0)")
    g.add_argument("--link-jitter-ms", type=_nonnegative_float("--link-jitter-ms"), default=0.0,
                   metavar="J", help="each frame's delay is D plus uniform in [-J, +J] ms, at least "
                   "0; frames overtake each other (default: 0)")
    g.add_argument("--link-duplicate", type=_probability("--link-duplicate"), default=0.0,
                   metavar="P", help="probability that a frame arrives twice (default: 0)")
    g.add_argument("--link-corrupt", type=_probability("--link-corrupt"), default=0.0, metavar="P",
                   help="probability that one bit of a frame's payload or checksum flips; the "
                   "receiver's CRC check rejects it (default: 0)")
    g.add_argument("--link-faults-from", type=_nonnegative_float("--link-faults-from"), default=0.0,
                   metavar="T", help="the faults begin at simulated second T; before it the link is "
                   "perfect, so a companion configures and engages first (default: 0)")


def link_faults_from_args(args: argparse.Namespace) -> LinkFaults:
    """The :class:`~plantsim.link.LinkFaults` of :func:`add_link_fault_options` (ConfigError if invalid)."""
    return LinkFaults(
        loss=args.link_loss,
        delay_ms=args.link_delay_ms,
        jitter_ms=args.link_jitter_ms,
        duplicate=args.link_duplicate,
        corrupt=args.link_corrupt,
        start_s=args.link_faults_from,
    )


class AutopilotOptions(TypedDict):
    """The :class:`~plantsim.server.ServerConfig` fields that :func:`add_autopilot_options` sets."""

    baud: int | None
    firmware: Firmware
    params: tuple[tuple[str, float], ...]
    rc_receiver: bool
    rc_lost: tuple[ReceiverWindow, ...]
    gcs: bool
    gcs_lost: tuple[ReceiverWindow, ...]
    rc_schedule: tuple[StickChange, ...]


def autopilot_options(args: argparse.Namespace) -> AutopilotOptions:
    """The :class:`~plantsim.server.ServerConfig` fields of :func:`add_autopilot_options`."""
    return {
        "baud": args.baud,
        "firmware": Firmware(args.firmware),
        "params": tuple(args.param),
        "rc_receiver": not args.no_rc_receiver,
        "rc_lost": tuple(args.rc_lost),
        "gcs": not args.no_gcs,
        "gcs_lost": tuple(args.gcs_lost),
        "rc_schedule": tuple(sorted(args.rc_channel, key=lambda c: c.time_s)),
    }


def build_parser() -> argparse.ArgumentParser:
    """The ``plantsim`` argument parser."""
    p = argparse.ArgumentParser(
        prog="plantsim",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--connect",
        default=DEFAULT_CONNECT,
        metavar="CONN",
        help="pymavlink connection string: udpout:HOST:PORT (send to a GCS/companion listening "
        "there), udpin:HOST:PORT (listen; replies go to every peer that has sent to it), tcp:HOST:PORT, "
        "tcpin:HOST:PORT, or a serial device, any path, with --baud or as DEVICE,BAUD "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--model",
        default=ModelKind.THESIS_ROLL.value,
        metavar="MODEL",
        help="plant model: thesis-roll is the thesis's G(s) (eq. 4.3.9, aileron deg -> roll deg); "
        "f16-lateral is the lateral-directional state space (eq. 2.3.1-2.3.4, aileron and rudder "
        "in, beta/phi/psi/p/r); both fly behind the Table 2.1.2 actuators. PATH.toml flies a model "
        "file (transfer function or state space, behind its own [actuator]; see "
        "protocol.modelfile). jsbsim:NAME flies a nonlinear aircraft of JSBSim's library (c172p, f16, "
        "pa28, 737, ...; --list-aircraft) trimmed straight and level at its surveyed speed and height, "
        "jsbsim:NAME@KCAS,FT at that condition (needs the jsbsim extra; see plantsim.jsbsim_plant) "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--list-aircraft", action="store_true",
        help="print JSBSim's aircraft: which trim straight and level, at what speed and height, with what "
        "aileron, and why the others do not (the survey cached with the package; exit 0)",
    )
    p.add_argument(
        "--survey", action="store_true",
        help="with --list-aircraft: survey the installed JSBSim library again (trim, tune, fly each; a few "
        "minutes) and print its JSON (what the cache holds) on stdout",
    )
    p.add_argument(
        "--clock",
        choices=[k.value for k in ClockKind],
        default=ClockKind.REALTIME.value,
        help="realtime (wall clock) or lockstep (one --period per accepted RC override after each "
        "ATTITUDE; see below) (default: %(default)s)",
    )
    p.add_argument(
        "--period",
        type=_positive_float("--period"),
        default=0.02,
        metavar="S",
        help="lockstep step [s] in [0.001, 1], rounded to the microsecond (default: %(default)s)",
    )
    p.add_argument(
        "--resend-after",
        type=_positive_float("--resend-after"),
        default=DEFAULT_RESEND_AFTER_S,
        metavar="S",
        help="lockstep: wall-clock silence [s] after which the latest ATTITUDE is sent again, for a "
        "lost frame either way; a companion whose answers can take longer (a slow solver, a loaded "
        "machine) still steps on every sample, only later (default: %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=_seed,
        default=None,
        metavar="N",
        help="seed of the sensor noise and disturbance; the same seed and inputs give the same "
        "lockstep run (default: unpredictable)",
    )
    p.add_argument(
        "--noise-deg",
        type=_nonnegative_float("--noise-deg"),
        default=0.0,
        metavar="SIGMA",
        help="standard deviation [deg] of Gaussian sensor noise on ATTITUDE.roll, one sample per "
        "simulation step (default: %(default)s, none)",
    )
    p.add_argument(
        "--disturbance",
        action="store_true",
        help="add the section 4.6 disturbance N(s) = 0.5/(s+4) [deg] to the roll angle, driven by "
        "seeded Gaussian white noise of spectral density 1 deg^2 s (stationary std 0.177 deg, "
        "correlation time 0.25 s) (default: off)",
    )
    p.add_argument(
        "--speed-profile",
        default=None,
        metavar="T:KCAS,...",
        help="a JSBSim aircraft's airspeed in flight: from simulated time T [s] on, fly KCAS (e.g. "
        "30:63,60:117 flies the trimmed speed, then 63 KCAS from 30 s, 117 from 60 s)",
    )
    p.add_argument(
        "--gain-scale",
        type=_positive_float("--gain-scale"),
        default=1.0,
        metavar="K",
        help="multiply the model's gain by K: a plant the controller's model does not match "
        "exactly, e.g. 0.9 or 1.1 for a 10 %% gain error (default: %(default)s)",
    )
    p.add_argument(
        "--max-time",
        type=_positive_float("--max-time"),
        default=None,
        metavar="S",
        help="exit cleanly (status 0) after S simulated seconds (default: run until SIGINT/SIGTERM)",
    )
    p.add_argument(
        "--signing-key-file",
        metavar="PATH",
        default=None,
        help="MAVLink 2 signing: sign everything we send with the key in PATH (first line: 64 hex "
        "digits, or a passphrase hashed with SHA-256 as MAVProxy's 'signing setup' does)",
    )
    p.add_argument(
        "--signing-key-env",
        metavar="VAR",
        default=None,
        help="as --signing-key-file, the key from environment variable VAR (keys are never taken on "
        "the command line, where the process list shows them)",
    )
    p.add_argument(
        "--require-signing",
        action="store_true",
        help="with a key: reject and count unsigned, badly signed and replayed (old timestamp) input, "
        "overrides included, as ArduPilot does once signing is set up",
    )
    p.add_argument(
        "--lockstep-poll-ms",
        type=_nonnegative_float("--lockstep-poll-ms", 10.0),
        default=0.0,
        metavar="MS",
        help="lockstep: after each send, poll the link without sleeping for MS [ms] before blocking "
        "(at most 10; default 0: a quicker single flight, at the price of a core spinning)",
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="print nothing to stderr but errors and warnings (no ready line, no exit summary)",
    )
    add_autopilot_options(p)
    add_link_fault_options(p)
    return p


def _speed_profile(text: str | None) -> tuple[tuple[float, float], ...]:
    if not text:
        return ()
    out = []
    for part in text.split(","):
        t, sep, v = part.partition(":")
        try:
            if not sep:
                raise ValueError
            out.append((float(t), float(v)))
        except ValueError:
            raise ConfigError("--speed-profile", f"{part!r} is not T:KCAS (e.g. 30:63,60:117)") from None
    return tuple(out)


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """The :class:`~plantsim.server.ServerConfig` for parsed arguments (ConfigError if invalid)."""
    sim = SimulationConfig(
        model=plant_model(args.model),
        roll_noise_rad=math.radians(args.noise_deg),
        disturbance=args.disturbance,
        gain_scale=args.gain_scale,
        speed_profile=_speed_profile(args.speed_profile),
    )
    return ServerConfig(
        connect=args.connect,
        clock=ClockKind(args.clock),
        period_s=args.period,
        seed=args.seed,
        sim=sim,
        max_time_s=args.max_time,
        signing_key=load_key(file=args.signing_key_file, env=args.signing_key_env),
        require_signing=args.require_signing,
        link_faults=link_faults_from_args(args),
        lockstep_poll_s=args.lockstep_poll_ms / 1000.0,
        resend_after_s=args.resend_after,
        **autopilot_options(args),
    )


def _list_aircraft(resurvey: bool) -> int:
    import json

    from plantsim.jsbsim_aircraft import cached_survey
    from plantsim.jsbsim_plant import jsbsim_available
    from plantsim.jsbsim_survey import survey

    if resurvey:
        if not jsbsim_available():
            print("plantsim: error: --survey needs the jsbsim package: pip install 'rollpilot[jsbsim]'", file=sys.stderr)
            return 2
        data = survey(progress=lambda m: print(f"plantsim: survey: {m}", file=sys.stderr, flush=True))
        print(json.dumps(data, indent=1, sort_keys=True))
        return 0
    data = cached_survey()
    rows = data.get("aircraft", {})
    print(f"JSBSim {data.get('jsbsim_version', '?')} library, surveyed: {sum(r.get('status') == 'trimmed' for r in rows.values())} "
          f"of {len(rows)} trim straight and level (plantsim --list-aircraft --survey redoes it)")
    for name, r in rows.items():
        if r.get("status") == "trimmed":
            c = r["condition"]
            fcs = ", roll FCS off (patched)" if r.get("roll_fcs_patched") else ""
            print(f"  jsbsim:{name:<16} trimmed at {c['speed_kcas']:g} KCAS, {c['height_ft']:g} ft; aileron "
                  f"{r['aileron_full_scale_deg']:.3g} deg at full stick{fcs}")
    for name, r in rows.items():
        if r.get("status") != "trimmed":
            why = r.get("reason") or (r.get("tried") or ["?"])[-1]
            print(f"  {name:<23} {r.get('status')}: {why[:110]}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run plantsim with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    die_with_parent_if_asked()  # started by tools sitl: never serve on for a tool that died
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.list_aircraft:
        return _list_aircraft(args.survey)
    if args.survey:
        parser.print_usage(sys.stderr)
        print("plantsim: error: --survey: only with --list-aircraft", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
    except ConfigError as exc:
        parser.print_usage(sys.stderr)
        print(f"plantsim: error: {exc}", file=sys.stderr)
        return 2

    stopping: dict[str, int | None] = {"signal": None}

    def _on_signal(signum: int, _frame: object) -> None:
        stopping["signal"] = signum

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def say(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    # what start-up built (modules, the dialect, the design) is never scanned again: a full
    # collection over it costs about 8 ms, a missed 250 Hz deadline when one falls in flight. Frozen
    # as it is, start-up's few hundred unreachable objects with it (their memory is kept): a
    # collection first would cost 20-25 ms of CPU to free them, a percent of a 120 s lockstep flight
    gc.freeze()
    try:
        summary = run(
            config,
            stop=lambda: stopping["signal"] is not None,
            on_ready=say,
            on_notice=lambda line: print(line, file=sys.stderr, flush=True),
        )
    except ConfigError as exc:
        parser.print_usage(sys.stderr)
        print(f"plantsim: error: {exc}", file=sys.stderr)
        return 2
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    say(summary.line())
    return 1 if summary.reason == "peer closed" else 0


if __name__ == "__main__":
    sys.exit(main())
