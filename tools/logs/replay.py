"""``python -m tools replay``: a recorded flight replayed offline through a rebuilt controller
(:mod:`tools.logs.replay_offline`), or live to an endpoint or to Foxglove (:mod:`tools.logs.replay_live`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict

from companion.config import parse_params
from protocol.errors import ConfigError
from tools.logs._progress import Progress
from tools.logs.errors import DamagedFileError, LogInputError
from tools.logs.replay_live import open_endpoint, replay_live, rx_datagrams, serve_live
from tools.logs.replay_offline import format_offline, replay_offline

__all__ = ["build_parser", "main"]


# -- command line -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools replay",
        description="Replay a flight recorded by the companion.\n\n"
        "--offline: rebuild the controller from the file's metadata (controller, model, parameters, rate,\n"
        "  aileron limit), reset it at each engagement as the companion did (from the last SERVO_OUTPUT_RAW),\n"
        "  feed it the recorded reference and true roll of every tick it stepped on, and check that its\n"
        "  commands (aileron rad, and PWM through the recorded RC mapping) equal the recorded ones EXACTLY.\n"
        "  Reports the first divergent tick. --param NAME=VALUE changes the controller to see where it diverges.\n"
        "--to CONNECTION: re-send the recorded vehicle side (rx frames) byte for byte to a live endpoint\n"
        "  (any pymavlink connection string, e.g. udpout:127.0.0.1:14550), original timing / --speed.\n"
        "--live [HOST:]PORT: serve the whole recording to Foxglove (Open connection > Foxglove WebSocket,\n"
        "  ws://127.0.0.1:PORT) as the companion's --live serves a flight, original timing / --speed;\n"
        "  playing starts when the first viewer subscribes (or after --wait-peer). Needs foxglove-sdk.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit status: 0 replayed (offline: every command equal), 1 offline divergence, 2 bad input.",
    )
    p.add_argument("flight", metavar="FLIGHT.mcap")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--offline", action="store_true", help="replay through the rebuilt controller and compare")
    mode.add_argument("--to", metavar="CONNECTION", help="send the recorded rx frames to this pymavlink connection")
    mode.add_argument("--live", metavar="[HOST:]PORT",
                      help="serve the recording to Foxglove over WebSocket (host 127.0.0.1 unless given; port 0: any free)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="offline: override a controller parameter (repeatable), e.g. --param kp=0.3")
    p.add_argument("--no-attitude-check", action="store_true",
                   help="offline: skip checking each tick's roll against the received ATTITUDE stream")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="live: time scale (2 = twice as fast; default 1)")
    p.add_argument("--wait-peer", type=float, default=30.0, metavar="S",
                   help="--to udpin: wait this long for the peer's first datagram; --live: for the first viewer "
                        "to subscribe, then play anyway (default 30 s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = None if args.quiet else Progress("replay: reading")
    try:
        if args.offline:
            overrides = parse_params(args.param)
            res = replay_offline(args.flight, overrides, check_attitude=not args.no_attitude_check, progress=prog)
            if prog is not None:
                prog.close()
            print(json.dumps(asdict(res) | {"equal": res.equal}, default=str) if args.json else format_offline(res))
            return 0 if res.equal else 1
        if args.param:
            raise ConfigError("--param", "only with --offline")
        if not (args.speed > 0 and math.isfinite(args.speed)):
            raise ConfigError("--speed", f"must be a positive number, got {args.speed}")
        if not (args.wait_peer >= 0 and math.isfinite(args.wait_peer)):
            raise ConfigError("--wait-peer", f"must be a number of seconds >= 0, got {args.wait_peer}")
        if args.live is not None:
            from companion.live import parse_live_address

            host, port = parse_live_address(args.live)

            def ready(url: str) -> None:
                if prog is not None:
                    prog.close()
                print(f"replay: serving {args.flight} on {url} (Foxglove: Open connection > Foxglove WebSocket); "
                      f"playing when a viewer subscribes (at most {args.wait_peer:g} s from now)", file=sys.stderr, flush=True)

            served = serve_live(args.flight, host, port, args.speed, wait_viewer_s=args.wait_peer, on_ready=ready)
            if args.json:
                print(json.dumps(asdict(served)))
            else:
                lv = served.live
                print(f"replay: served {served.messages} messages on {served.topics} topics at {served.url}: "
                      f"{served.recorded_span_s:.3f} s recorded in {served.wall_s:.3f} s at --speed {args.speed:g}, "
                      f"worst lateness {served.max_late_us:.0f} us; {lv.get('clients', 0)} viewer(s), "
                      f"{lv.get('offered', 0)} messages offered to them, {lv.get('overflows', 0)} queue overflows")
            return 0
        grams = rx_datagrams(args.flight, progress=prog)
        if prog is not None:
            prog.close()
        conn = open_endpoint(args.to, args.wait_peer)
        send = None if args.quiet else Progress(f"replay: sending to {args.to}", unit="datagrams")
        try:
            res_live = replay_live(grams, conn.write, args.speed, progress=send)
        finally:
            conn.close()
            if send is not None:
                send.close()
        if args.json:
            print(json.dumps(asdict(res_live)))
        else:
            print(f"replay: sent {res_live.frames} rx frames in {res_live.datagrams} datagrams ({res_live.bytes} bytes) to {args.to}: "
                  f"{res_live.recorded_span_s:.3f} s recorded in {res_live.wall_s:.3f} s at --speed {args.speed:g}, "
                  f"worst lateness {res_live.max_late_us:.0f} us, {res_live.send_errors} send errors")
        return 0
    except (LogInputError, DamagedFileError, ConfigError) as exc:
        if prog is not None:
            prog.close()
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
