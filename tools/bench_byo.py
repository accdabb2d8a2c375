"""The bring-your-own-aircraft path with defaults, measured: excite, identify, fly a 20 deg bank.

``python -m tools.bench_byo --aircraft c172p --amplitude 1 2 3`` flies, for each aircraft and
excitation amplitude, the path a new user takes (every step the real program over loopback UDP in
lockstep):

1. ``companion --excite 3211 --amplitude A --duration S`` on ``plantsim --model jsbsim:NAME``;
2. ``tools identify excite.mcap --out model.toml`` with its defaults (its choice printed);
3. ``companion --model model.toml --reference step --amplitude 20`` (the default controller for a
   model file) on the same aircraft, optionally at another speed (``--speed-factor``: the plant
   flies ``jsbsim:NAME@KCAS,FT`` at that multiple of the identification speed).

Printed per flight: the hold (largest |roll - 20| over the last 20 s), the time the true roll
(ATTITUDE) first enters 20 +- 1 deg and stays there, the peak, the companion's exit status and
releases. The figures are measured, never asserted: a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ENV = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")


def _fly(comp_args: list[str], plant_args: list[str], timeout_s: float = 900.0) -> tuple[int, str, str, str]:
    """One lockstep flight: the companion's exit, stdout and stderr, and the plant's stderr."""
    from tools.sitl import free_udp_port, wait_udp_bound

    port = free_udp_port()
    comp = subprocess.Popen([sys.executable, "-m", "companion.cli", "--connect", f"udpin:127.0.0.1:{port}",
                             "--clock", "lockstep", "--connect-timeout", "60", *comp_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, text=True)
    wait_udp_bound(port, 30.0, alive=lambda: comp.poll() is None)
    plant_err = tempfile.TemporaryFile(mode="w+")
    plant = subprocess.Popen([sys.executable, "-m", "plantsim.cli", "--connect", f"udpout:127.0.0.1:{port}",
                              "--clock", "lockstep", "--quiet", *plant_args],
                             stdout=subprocess.DEVNULL, stderr=plant_err, env=ENV)
    try:
        out, err = comp.communicate(timeout=timeout_s)
    finally:
        if plant.poll() is None:
            plant.terminate()
            plant.wait(10)
        plant_err.seek(0)
        perr = plant_err.read()
        plant_err.close()
    return comp.returncode, out, err, perr


def hold_figures(path: str, target_deg: float = 20.0) -> dict[str, float]:
    """Hold, reach and peak of the true roll (ATTITUDE) of a step flight to ``target_deg``."""
    from tools.logs.columns import read_columns
    from tools.logs.metrics import control_arrays

    c = control_arrays(read_columns(path, decode=["companion/control"]))
    t, r, roll = c["t_s"], np.degrees(c["reference_rad"]), np.degrees(c["roll_rad"])
    nz = np.nonzero(np.abs(r) > 0)[0]
    t_step = float(t[nz[0]]) if nz.size else float(t[0])
    after = t >= t_step
    err = np.abs(roll - target_deg)
    last = t >= t[-1] - 20.0
    out = np.nonzero(after & (err > 1.0))[0]
    reach = float(t[out[-1] + 1] - t_step) if out.size and out[-1] + 1 < len(t) else (0.0 if not out.size else float("inf"))
    return {"hold_deg": float(np.max(err[last])), "mean_last_deg": float(np.mean(roll[last])),
            "reach_s": reach, "peak_deg": float(np.max(roll[after]))}


def run_case(aircraft: str, amplitude: float, args: argparse.Namespace, work: Path) -> dict[str, Any]:
    from tools.identify.cli import main as identify

    tag = f"{aircraft}-{amplitude:g}"
    if args.model_from:
        return _step(aircraft, amplitude, args, work, Path(args.model_from) / f"{tag}.toml",
                     {"aircraft": aircraft, "amplitude_deg": amplitude, "choice": "(model from an earlier run)",
                      "identify_stderr": []})
    excite = str(work / f"{tag}-excite.mcap")
    rc, _out, err, _perr = _fly(["--excite", args.excite, "--amplitude", f"{amplitude:g}", "--duration", f"{args.excite_seconds + 1:g}",
                    "--record", excite], ["--model", f"jsbsim:{aircraft}", "--seed", "1", "--noise-deg", "0.05"])
    res: dict[str, Any] = {"aircraft": aircraft, "amplitude_deg": amplitude, "excite_exit": rc}
    if rc != 0:
        res["error"] = err.strip().splitlines()[-3:]
        return res
    model = work / f"{tag}.toml"
    import contextlib
    import io

    buf, ebuf = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(ebuf):
        irc = identify([excite, "--out", str(model), "--json", "--no-plot"])
    res["identify_exit"] = irc
    res["identify_stderr"] = [x for x in ebuf.getvalue().splitlines() if "warn" in x.lower()]
    if irc != 0:
        res["error"] = ebuf.getvalue().strip().splitlines()[-3:]
        return res
    ident = json.loads(buf.getvalue())
    res["choice"] = (ident.get("choice") or [""])[0]
    res["order"] = ident.get("order")
    return _step(aircraft, amplitude, args, work, model, res)


def _step(aircraft: str, amplitude: float, args: argparse.Namespace, work: Path, model: Path,
          res: dict[str, Any]) -> dict[str, Any]:
    tag = f"{aircraft}-{amplitude:g}-x{args.speed_factor:g}"
    plant_model = f"jsbsim:{aircraft}"
    if args.speed_factor != 1.0:
        from plantsim.jsbsim_aircraft import setup_condition

        cond = setup_condition(aircraft, None)
        plant_model = f"jsbsim:{aircraft}@{cond.speed_kcas * args.speed_factor:.0f},{cond.height_ft:.0f}"
    res["plant"] = plant_model
    step = str(work / f"{tag}-step.mcap")
    t0 = time.monotonic()
    rc, out, err, perr = _fly(["--model", str(model), "--reference", "step", "--amplitude", "20", "--duration",
                         f"{args.step_seconds:g}", "--record", step, "--json", *args.companion_arg],
                   ["--model", plant_model, "--seed", "2", "--noise-deg", "0.05"])
    res["step_exit"] = rc
    res["step_wall_s"] = round(time.monotonic() - t0, 1)
    res["releases"] = [x for x in err.splitlines() if "releas" in x.lower() or "follow the model" in x][:3]
    try:
        res["model_check"] = json.loads(out).get("model_check") or {}
    except ValueError:
        res["model_check"] = {}
    res["warnings"] = [x for x in err.splitlines() if "warn" in x.lower()][:3]
    try:
        res.update(hold_figures(step))
    except (KeyError, IndexError, ValueError, OSError):
        # no control records: the flight did not happen (a plant that cannot trim there, ...)
        why = (perr.strip().splitlines() or err.strip().splitlines() or ["no control records"])[-1]
        res["error"] = f"{plant_model}: {why}"
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_byo", description=__doc__.split("\n\n")[0])
    p.add_argument("--aircraft", nargs="+", default=["c172p"], metavar="NAME", help="JSBSim aircraft (default c172p)")
    p.add_argument("--amplitude", nargs="+", type=float, default=[2.0], metavar="DEG",
                   help="excitation amplitudes (default 2 deg, the companion's default)")
    p.add_argument("--excite", default="3211")
    p.add_argument("--excite-seconds", type=float, default=30.0)
    p.add_argument("--step-seconds", type=float, default=60.0)
    p.add_argument("--speed-factor", type=float, default=1.0, help="fly the step at this multiple of the trim speed")
    p.add_argument("--companion-arg", action="append", default=[], metavar="ARG", help="extra companion argument")
    p.add_argument("--model-from", default=None, metavar="DIR",
                   help="skip the excitation and identification: fly the model files a --keep DIR of an earlier run holds")
    p.add_argument("--keep", default=None, metavar="DIR", help="keep the recordings and models here")
    args = p.parse_args(argv)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_byo-"))
    work.mkdir(parents=True, exist_ok=True)
    print("aircraft   amp  hold(max|e|,last 20s)  reach(1deg)  peak   exit  choice")
    for ac in args.aircraft:
        for a in args.amplitude:
            r = run_case(ac, a, args, work)
            if "hold_deg" not in r:
                print(f"{ac:<10} {a:>4g}  FAILED {r.get('error')}", flush=True)
                continue
            print(f"{ac:<10} {a:>4g}  {r['hold_deg']:6.2f} deg (mean {r['mean_last_deg']:.2f})  {r['reach_s']:6.1f} s"
                  f"  {r['peak_deg']:5.1f}  {r['step_exit']}  {r['choice']}", flush=True)
            mc = r["model_check"]
            if mc:
                print(f"    model check: worst |roll - prediction| {mc['max_abs_error_deg']:.2f} deg, reports "
                      f"{mc['reports']}; expected settling {mc['expected_settling_s']:.2f} s, tracking limit "
                      f"{mc['tracking_s']:.1f} s", flush=True)
            for w in r["identify_stderr"] + r["warnings"] + r["releases"]:
                print(f"    {w}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
