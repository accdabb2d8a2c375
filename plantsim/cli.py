"""``plantsim``: run the simulated ArduPilot Plane on a MAVLink connection."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable, Sequence

from plantsim.dynamics import SimulationConfig
from plantsim.link import DEFAULT_CONNECT
from plantsim.models import ModelKind, plant_model
from plantsim.server import ClockKind, ServerConfig, run
from protocol.errors import ConfigError
from protocol.signing import load_key

__all__ = ["build_parser", "config_from_args", "main"]

_DESCRIPTION = """\
A software-in-the-loop fixed-wing plant that behaves like an ArduPilot Plane over MAVLink 2:
system 1 component 1, HEARTBEAT at 1 Hz (armed, MANUAL), ATTITUDE at 50 Hz, SERVO_OUTPUT_RAW at
10 Hz, SYS_STATUS and SYSTEM_TIME at 1 Hz (MAV_CMD_SET_MESSAGE_INTERVAL changes them),
RC_CHANNELS_OVERRIDE from SYSID_MYGCS drives the aileron (RCMAP_ROLL, RCn_MIN/TRIM/MAX/REVERSED),
parameters over PARAM_REQUEST_*/PARAM_SET, MANUAL and FBWA modes.
"""

_EPILOG = """\
clocks:
  realtime   simulated time follows the wall clock (1 ms internal steps); streams go out on
             their intervals; RC override timeout (RC_OVERRIDE_TIME) on the simulated clock,
             which here is the wall clock.
  lockstep   the plant sends ATTITUDE for t=0, then waits: the first RC_CHANNELS_OVERRIDE it
             accepts after each ATTITUDE advances exactly one --period and the ATTITUDE for the
             new state goes out (time_boot_ms + period), with the other streams that fell due in
             simulated time. After 0.5 s of wall-clock silence the latest ATTITUDE is sent again,
             unchanged. HEARTBEAT stays on the wall clock; override timeout on simulated time.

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


def _nonnegative_float(option: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option}: {text!r} is not a number") from None
        if not (math.isfinite(v) and v >= 0.0):
            raise argparse.ArgumentTypeError(f"{option}: must be a number >= 0, got {text!r}")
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
        "tcpin:HOST:PORT, or a serial device[,BAUD] (default: %(default)s)",
    )
    p.add_argument(
        "--model",
        default=ModelKind.THESIS_ROLL.value,
        metavar="MODEL",
        help="plant model: thesis-roll is the thesis's G(s) (eq. 4.3.9, aileron deg -> roll deg); "
        "f16-lateral is the lateral-directional state space (eq. 2.3.1-2.3.4, aileron and rudder "
        "in, beta/phi/psi/p/r); both fly behind the Table 2.1.2 actuators. PATH.toml flies a model "
        "file (transfer function or state space, behind its own [actuator]; see "
        "protocol.modelfile). jsbsim:c172p and jsbsim:f16 fly a nonlinear JSBSim aircraft trimmed "
        "straight and level (needs the jsbsim extra; see plantsim.jsbsim_plant) "
        "(default: %(default)s)",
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
        "--quiet",
        action="store_true",
        help="print nothing to stderr but errors (no ready line, no exit summary)",
    )
    return p


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """The :class:`~plantsim.server.ServerConfig` for parsed arguments (ConfigError if invalid)."""
    sim = SimulationConfig(
        model=plant_model(args.model),
        roll_noise_rad=math.radians(args.noise_deg),
        disturbance=args.disturbance,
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
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run plantsim with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        config = config_from_args(args)
    except ConfigError as exc:
        parser.print_usage(sys.stderr)
        print(f"plantsim: error: {exc}", file=sys.stderr)
        return 2

    stopping = {"signal": None}

    def _on_signal(signum: int, _frame: object) -> None:
        stopping["signal"] = signum

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def say(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    try:
        summary = run(config, stop=lambda: stopping["signal"] is not None, on_ready=say)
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
