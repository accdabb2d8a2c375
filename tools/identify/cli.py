"""``python -m tools identify FLIGHT.mcap --out MODEL.toml``: a roll model from a recorded flight.

Reads the commanded aileron and the ATTITUDE roll (:mod:`tools.identify.data`), fits a
continuous-time output-error model (:mod:`tools.identify.fit`), reports the fit on held-out data,
poles, zeros and DC gain, compares it with the true model when one is known, draws a Bode plot and
writes the model in the model-file format (:mod:`protocol.modelfile`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from protocol.modelfile import (
    DEFAULT_ACTUATOR,
    ActuatorSpec,
    ModelFile,
    ModelFileError,
    TransferFunctionModel,
    dump_model,
    parse_model_text,
)
from tools._outputs import add_overwrite, refusal

from .choose import as_seen_by_the_loop
from .fit import MIN_VAF_PCT, Identification, IdentificationError, identify, simulate

if TYPE_CHECKING:
    from .data import FlightData

__all__ = ["build_parser", "main", "compare", "BAND_RAD_S"]

BAND_RAD_S = (0.2, 5.0)
"""Band the fit is compared with the true model over [rad/s]."""

_EPILOG = """\
what is fitted:
  roll(s)/aileron(s) = N(s)/D(s) behind the aileron actuator lag 1/(tau s + 1) of the written file
  (--actuator-lag), so that N/D is the airframe alone; n poles (stable by construction) and n-1 or
  n-2 zeros; scipy least_squares on the simulated output (output error), numerator by linear least
  squares at each step. The first 2/3 of the record estimates, the last 1/3 validates (VAF = variance
  accounted for, on the simulated output).

how the model is chosen (--choose loop, the default):
  candidates: orders 1-4 (--order N or --choose fit: the fit-only choice, as before), n-1 and n-2 zeros, with and without a drift trend (or --trend),
  actuator lag 0 and 0.0495 s (or --actuator-lag). Every candidate within 5 points of the best held-out
  VAF is a plausible truth. The companion's controller for a model file (pi-ffc: the tuning rule's PI,
  60 deg phase margin) is designed on each plausible model and its step simulated on every plausible
  model (behind its lag and the 50 Hz loop's delay); the model whose controller has the best worst-case
  settling wins. Where that PI is slow (worst case beyond 10 s: a slow roll subsidence caps a PI's
  crossover), the same is done for pid (the PID rule); the PID is chosen only if it holds EVERY plausible
  model at least 2x faster with <= 20 % overshoot. The file says which kind it was validated with
  (controller = "pi-ffc" or "pid"; pi-ffc, not validated, with --choose fit or --order): the companion
  flies that kind for it unless --controller says otherwise. What was chosen, why, and the table are
  printed and written into the file's comment.
  A short (< 20 s) or small excitation, or plausible models whose controllers fail on each other, give a
  warning on stderr (and in the JSON).

exit status: 0 model written; 1 no model (no excitation, no fit): the reason is printed;
2 bad options or an unreadable file.
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools identify", description=__doc__.splitlines()[0],
                                epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("flight", metavar="FLIGHT.mcap", help="a recorded flight (an excitation flight is best)")
    p.add_argument("--out", metavar="MODEL.toml", required=True, help="the model file to write")
    p.add_argument("--order", type=int, default=None, metavar="N",
                   help="number of poles, 1-8 (default: chosen by held-out VAF among 1-5)")
    p.add_argument("--truth", metavar="MODEL", default=None,
                   help="the true model (built-in name or model file) to compare with; by default the model "
                   "the companion flew for, from the recording's metadata, when it names one")
    p.add_argument("--plot", metavar="PNG", default=None,
                   help="Bode plot and time-domain fit (default: MODEL.toml with .png)")
    p.add_argument("--no-plot", action="store_true", help="write no plot")
    p.add_argument("--name", default=None, help="the model's name (default: identified-<flight stem>)")
    p.add_argument("--actuator-lag", type=float, default=None, metavar="S",
                   help="aileron lag time constant in front of the fitted airframe [s] (default: chosen with the "
                   f"model between 0, a direct aileron, and {DEFAULT_ACTUATOR.lag_s:g} s, the thesis's servo)")
    p.add_argument("--aileron-full-scale-deg", type=float, default=DEFAULT_ACTUATOR.limit_deg, metavar="DEG",
                   help="aileron at full PWM travel, for flights without controller records (default %(default)s)")
    p.add_argument("--start", type=float, default=None, metavar="S", help="use the record from this vehicle time [s]")
    p.add_argument("--end", type=float, default=None, metavar="S", help="use the record up to this vehicle time [s]")
    p.add_argument("--allow-unstable", action="store_true",
                   help="let one real pole (odd orders) be unstable, e.g. an aircraft's slow spiral divergence; "
                   "the model file then says allow_unstable = true")
    p.add_argument("--trend", action="store_true", default=None,
                   help="fit an offset and a constant drift rate of the roll beside the model (a slow motion the "
                   "aileron does not explain, such as a spiral mode); the VAF is of model plus trend (default: "
                   "with and without are both candidates)")
    p.add_argument("--choose", choices=("loop", "fit"), default="loop",
                   help="how the model is chosen among the candidates: loop (default) designs the controller on "
                   "each plausible one and simulates it on the others, keeping the one whose controller holds "
                   "them all best (tools.identify.choose); fit: the fewest parameters near the best held-out VAF")
    p.add_argument("--seed", type=int, default=0, help="seed of the fit's extra starting points (default 0)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_overwrite(p)
    return p


def _load_model(value: str) -> ModelFile:
    from tools.report.plantfile import load_model

    return load_model(value)


def _freq(num: ArrayLike, den: ArrayLike, w: np.ndarray) -> np.ndarray:
    s = 1j * w
    return np.polyval(np.asarray(num), s) / np.polyval(np.asarray(den), s)


def compare(num: ArrayLike, den: ArrayLike, truth: ModelFile, band: tuple[float, float] = BAND_RAD_S) -> dict[str, float]:
    """Largest magnitude [dB] and phase [deg] difference of ``num/den`` from ``truth`` over ``band``."""
    w = np.geomspace(band[0], band[1], 400)
    tn, td = truth.roll_tf()
    r = _freq(num, den, w) / _freq(tn, td, w)
    return {"max_gain_error_db": float(np.max(np.abs(20 * np.log10(np.abs(r))))),
            "max_phase_error_deg": float(np.max(np.abs(np.degrees(np.angle(r))))),
            "band_low_rad_s": band[0], "band_high_rad_s": band[1]}


def _plot(path: str, data: FlightData, ident: Identification, truth: ModelFile | None, truth_label: str,
          yhat: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import csd, welch

    b = ident.best
    w = np.geomspace(0.02, 30.0, 600)
    g = _freq(b.num, b.den, w)
    fig, ax = plt.subplots(3, 1, figsize=(10, 11))
    ax[0].semilogx(w, 20 * np.log10(np.abs(g)), "C0", lw=2, label=f"identified (order {b.order})")
    ax[1].semilogx(w, np.degrees(np.unwrap(np.angle(g))), "C0", lw=2)
    # the data's own estimate (Welch cross/auto spectra), with the actuator lag removed
    fs = 1.0 / data.dt_s
    nper = min(len(data.u_deg), int(2 ** math.floor(math.log2(max(64, len(data.u_deg) / 4)))))
    f, puu = welch(data.u_deg, fs=fs, nperseg=nper)
    _, puy = csd(data.u_deg, data.y_deg, fs=fs, nperseg=nper)
    we = 2 * np.pi * f
    keep = (we > 0) & (we <= 30) & (puu > 1e-6 * puu.max())
    he = puy[keep] / puu[keep]
    if not data.actuator_in_data:
        he = he * (1j * we[keep] * ident.tau_s + 1)
    # the ZOH half-sample delay of a sampled command
    he = he * np.exp(0.5j * we[keep] * data.dt_s)
    ax[0].semilogx(we[keep], 20 * np.log10(np.abs(he)), ".", color="0.5", ms=4, label="from the data (Welch)")
    ax[1].semilogx(we[keep], np.degrees(np.unwrap(np.angle(he))), ".", color="0.5", ms=4)
    if truth is not None:
        tn, td = truth.roll_tf()
        gt = _freq(tn, td, w)
        ax[0].semilogx(w, 20 * np.log10(np.abs(gt)), "k--", lw=1.2, label=truth_label)
        ph = np.degrees(np.unwrap(np.angle(gt)))
        ph0 = np.degrees(np.unwrap(np.angle(g)))
        ph += 360.0 * np.round((ph0[0] - ph[0]) / 360.0)
        ax[1].semilogx(w, ph, "k--", lw=1.2)
    for a in ax[:2]:
        a.axvspan(BAND_RAD_S[0], BAND_RAD_S[1], color="0.93", zorder=0)
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("frequency [rad/s]")
    ax[0].set_ylabel("|roll / aileron| [dB]")
    ax[1].set_ylabel("phase [deg]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("Bode plot of the identified airframe (actuator lag removed); shaded: 0.2-5 rad/s")
    n = ident.n_estimation
    ax[2].plot(data.t_s, data.y_deg, color="0.6", lw=1, label="ATTITUDE roll (measured)")
    with_trend = " + trend" if any(b.trend) else ""
    ax[2].plot(data.t_s[:n], yhat[:n], "C0", lw=1.2, label=f"model{with_trend}, estimation part")
    ax[2].plot(data.t_s[n:], yhat[n:], "C3", lw=1.2,
               label=f"model{with_trend}, held out (VAF {b.vaf_validation_pct:.2f} %{', trend refitted' if with_trend else ''})")
    ax2 = ax[2].twinx()
    ax2.plot(data.t_s, data.u_deg, "C2", lw=0.8, alpha=0.6)
    ax2.set_ylabel("aileron about trim [deg]", color="C2")
    ax[2].set_xlabel("time [s]")
    ax[2].set_ylabel("roll about start [deg]")
    ax[2].grid(True, alpha=0.3)
    ax[2].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cplx(z: ArrayLike) -> list[list[float]]:
    return [[float(np.real(x)), float(np.imag(x))] for x in np.sort_complex(np.atleast_1d(z))]


def _fmt_c(z: ArrayLike) -> str:
    zs = np.sort_complex(np.atleast_1d(z))
    return ", ".join(f"{x.real:.4g}{x.imag:+.4g}j" if abs(x.imag) > 1e-9 else f"{x.real:.4g}" for x in zs) or "none"


AUTO_ORDERS = (1, 2, 3, 4)
"""Orders tried when the model is chosen by its loop (each with n-1 and n-2 zeros, with and without trend)."""
MIN_EXCITATION_S = 20.0
"""A record shorter than this gets a warning: too short to tell slow modes apart."""


def _identify(args: argparse.Namespace, data: FlightData,
              progress: Any) -> tuple[Identification, float, list[str], list[str], str | None]:
    """Fit the candidates and choose one; (identification, actuator lag, explanation, warnings, the
    controller kind for the file: the one the choice validated, pi-ffc when the model was not chosen
    by its loop)."""
    from .choose import LOOP_DELAY_S, Candidate, choose

    warnings: list[str] = []
    duration = float(data.t_s[-1])
    if duration < MIN_EXCITATION_S:
        warnings.append(f"the record is {duration:.1f} s long, under {MIN_EXCITATION_S:g} s: too short to tell slow "
                        "roll modes apart (fly --duration 40 or more)")
    sd_u = float(np.std(data.u_deg))
    if sd_u < 0.5:
        warnings.append(f"the aileron excitation is small ({sd_u:.2g} deg standard deviation): the roll it causes may "
                        "drown in noise and drift (fly --amplitude 1 or more)")
    if data.actuator_in_data:
        taus = [0.0]
    elif args.actuator_lag is not None:
        taus = [args.actuator_lag]
    else:
        taus = [0.0, DEFAULT_ACTUATOR.lag_s]
    trends = [bool(args.trend)] if args.trend is not None else [False, True]
    if args.choose == "fit" or args.order is not None:
        # the shape as asked: one lag (asked, or the thesis's servo), trend only with --trend
        lag = args.actuator_lag if args.actuator_lag is not None else DEFAULT_ACTUATOR.lag_s
        tau = 0.0 if data.actuator_in_data else lag
        trends = [bool(args.trend)]
        ident = identify(data.u_deg, data.y_deg, data.dt_s, tau_s=tau, order=args.order, band_rad_s=BAND_RAD_S,
                         seed=args.seed, progress=progress, allow_unstable=args.allow_unstable, trend=trends[-1])
        # not chosen by its loop: the kind identified models flew before the choice (the PI rule's)
        return ident, lag, [], warnings, "pi-ffc"
    runs: list[tuple[float, bool, Identification]] = []
    orders = AUTO_ORDERS
    for tau in taus:
        for trend in trends:
            progress(f"candidates with actuator lag {tau:g} s, {'with' if trend else 'without'} trend")
            runs.append((tau, trend, identify(data.u_deg, data.y_deg, data.dt_s, tau_s=tau, orders=orders,
                                              band_rad_s=BAND_RAD_S, seed=args.seed, progress=None,
                                              allow_unstable=args.allow_unstable, trend=trend, strict=False)))
    cands: list[Candidate] = []
    where: list[tuple[int, tuple[int, int]]] = []
    for k, (tau, trend, ident) in enumerate(runs):
        for (n, z), f in ident.fits.items():
            if not math.isfinite(f.vaf_validation_pct):
                continue
            label = f"order {n}, {z} zero(s), lag {tau:g} s{', trend' if trend else ''}"
            cands.append(Candidate(label, f.num, f.den, tau, f.vaf_validation_pct, n + z + 1 + (2 if trend else 0)))
            where.append((k, (n, z)))
    if not cands:
        raise IdentificationError("the held-out part of the record has no roll variation to validate on")
    progress(f"designing and cross-simulating the controllers of the plausible models among {len(cands)}")
    ch = choose(cands, u_limit_rad=math.radians(args.aileron_full_scale_deg))
    k, shape = where[ch.index]
    tau, trend, base = runs[k]
    best = base.fits[shape]
    if not best.vaf_validation_pct >= MIN_VAF_PCT:
        raise IdentificationError(
            f"no model fits: the best held-out VAF is {best.vaf_validation_pct:.1f} % (below {MIN_VAF_PCT:g} %); "
            "the roll does not follow the aileron linearly (closed-loop disturbance, saturation, or too little excitation)")
    lines = [f"chosen: {cands[ch.index].label}, because {ch.why}",
             f"written as the loop sees it: the airframe behind the {tau:g} s actuator lag and the loop's "
             f"{LOOP_DELAY_S:g} s delay (as a lag), in the transfer function; the file's actuator lag is 0"]
    if ch.design:
        lines.append(f"its controller: {ch.design}")
    def fmt(w: float) -> str:
        return "fails" if w >= 1e3 else f"{w:.2f} s"

    for i in ch.plausible:
        mark = "*" if i == ch.index else " "
        lines.append(f"{mark} {cands[i].label}: held-out VAF {cands[i].vaf_validation_pct:.2f} %, worst settling "
                     + (f"pi-ffc {fmt(ch.worst[i])}, pid {fmt(ch.worst_pid[i])}" if ch.worst_pid is not None
                        else fmt(ch.worst[i])))
    warnings += ch.warnings
    ident = Identification(best=best, scores=base.scores, chosen_by=f"{cands[ch.index].label} ({ch.why})",
                           n_estimation=base.n_estimation, n_validation=base.n_validation, dt_s=base.dt_s,
                           tau_s=tau, fits=base.fits)
    return ident, tau, lines, warnings, ch.kind


HUD_TOPIC = "mavlink/rx/VFR_HUD"


def _mean_airspeed(flight: Any) -> float | None:
    """The mean airspeed VFR_HUD reported during the flight [m/s] (the model's reference airspeed), or
    None when the recording has none (a plant or autopilot that sends no VFR_HUD)."""
    hud = flight.topic(HUD_TOPIC)
    if hud is None or "airspeed" not in hud.columns:
        return None
    v = np.asarray(hud["airspeed"], dtype=float)
    v = v[np.isfinite(v) & (v > 1.0)]
    return round(float(np.mean(v)), 2) if v.size else None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.order is not None and not 1 <= args.order <= 8:
        parser.error(f"--order must be in 1..8, got {args.order}")
    if args.actuator_lag is not None and not (math.isfinite(args.actuator_lag) and 0.0 <= args.actuator_lag <= 10.0):
        parser.error(f"--actuator-lag must be in [0, 10] s, got {args.actuator_lag}")

    outputs = [("--out", args.out)]
    if not args.no_plot:
        outputs.append(("--plot" if args.plot else "--out (its plot, .png)", args.plot or str(Path(args.out).with_suffix(".png"))))
    for option, path in outputs:
        if (refused := refusal(option, [path], args.overwrite)) is not None:
            print(f"identify: error: {refused}", file=sys.stderr)
            return 2

    def progress(msg: str) -> None:
        if not args.json:
            print(f"identify: {msg}", file=sys.stderr, flush=True)

    from tools.logs.columns import read_columns
    from tools.logs.errors import DamagedFileError, LogInputError

    from .data import ATTITUDE_TOPIC, CONTROL_TOPIC, SERVO_TOPIC, flight_data

    t0 = time.perf_counter()
    try:
        topics_read = [ATTITUDE_TOPIC, CONTROL_TOPIC, SERVO_TOPIC, HUD_TOPIC]
        flight = read_columns(args.flight, decode=topics_read, topic_filter=topics_read)
    except (LogInputError, DamagedFileError, OSError) as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 2
    truth: ModelFile | None = None
    truth_label = ""
    try:
        if args.truth:
            truth = _load_model(args.truth)
            truth_label = f"true model ({args.truth})"
    except (ModelFileError, OSError) as exc:
        parser.error(f"--truth: {exc}")
    try:
        data = flight_data(flight, aileron_full_scale_deg=args.aileron_full_scale_deg, start_s=args.start,
                           end_s=args.end)
        if truth is None:
            # the model the companion flew its controller for; an excitation flight flies none
            cfg = data.metadata.get("config", {})
            known = "" if cfg.get("excitation") else str(cfg.get("model", "") or "")
            if known:
                try:
                    truth = _load_model(known)
                    truth_label = f"the model the companion flew for ({known}, recording metadata)"
                except (ModelFileError, OSError):
                    truth = None
        progress(f"{len(data.u_deg)} samples at {1 / data.dt_s:.4g} Hz ({data.t_s[-1]:.1f} s); aileron: "
                 f"{data.aileron_source}")
        ident, lag, choice_lines, warnings, kind = _identify(args, data, progress)
        folded = bool(choice_lines)
    except IdentificationError as exc:
        print(f"identify: no model: {exc}", file=sys.stderr)
        if args.json:
            print(json.dumps({"flight": args.flight, "model": None, "reason": str(exc)}, indent=2))
        return 1
    b = ident.best
    name = args.name or f"identified-{Path(args.flight).stem}"
    num_w, den_w, lag_w = b.num, b.den, lag
    if folded:
        # the model as the 50 Hz loop sees it: the lag and the loop's delay inside the transfer function
        # (the companion designs on the transfer function alone), so the file's actuator adds none
        num_w, den_w = as_seen_by_the_loop(b.num, b.den, lag)
        lag_w = 0.0
    actuator = ActuatorSpec(lag_s=lag_w, rate_deg_s=DEFAULT_ACTUATOR.rate_deg_s,
                            limit_deg=args.aileron_full_scale_deg)
    unstable = bool(np.any(b.poles.real > 0))
    airspeed = _mean_airspeed(flight)
    mf = ModelFile(name=name, model=TransferFunctionModel(num=num_w, den=den_w), actuator=actuator,
                   allow_unstable=unstable, airspeed_m_s=airspeed, controller=kind,
                   description=f"identified from {Path(args.flight).name}: order {b.order}, held-out VAF "
                   f"{b.vaf_validation_pct:.3f} %")
    cmp = compare(b.num, b.den, truth) if truth is not None else None
    comment = [f"identified by python -m tools identify from {Path(args.flight).name}",
               f"aileron: {data.aileron_source}", f"order chosen: {ident.chosen_by}",
               f"VAF {b.vaf_estimation_pct:.3f} % on the estimation part ({ident.n_estimation} samples), "
               f"{b.vaf_validation_pct:.3f} % held out ({ident.n_validation} samples)",
               f"poles: {_fmt_c(b.poles)}", f"zeros: {_fmt_c(b.zeros)}", f"DC gain: {b.dc_gain:.5g} deg/deg"]
    if cmp is not None:
        comment.append(f"against {truth_label}: max {cmp['max_gain_error_db']:.3f} dB, "
                       f"{cmp['max_phase_error_deg']:.3f} deg over {BAND_RAD_S[0]}-{BAND_RAD_S[1]} rad/s")
    text = dump_model(mf, comment="\n".join(comment))
    parse_model_text(text, source=args.out)  # what we write must read back (stable, proper)
    try:
        Path(args.out).write_text(text, encoding="utf-8")
    except OSError as exc:
        print(f"identify: error: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    plot = None
    if not args.no_plot:
        plot = args.plot or str(Path(args.out).with_suffix(".png"))
        yhat = simulate(np.array(b.num), np.array(b.den), ident.tau_s, data.u_deg, data.dt_s)
        if any(b.trend):  # as the VAF: the estimation part's trend there, one refitted on the held-out part
            n = ident.n_estimation
            yhat[:n] += b.trend[0] + b.trend[1] * data.t_s[:n]
            tt = np.column_stack((np.ones(len(yhat) - n), data.t_s[n:] - data.t_s[n]))
            c, *_ = np.linalg.lstsq(tt, data.y_deg[n:] - yhat[n:], rcond=None)
            yhat[n:] += tt @ c
        _plot(plot, data, ident, truth, truth_label, yhat)
    result: dict[str, Any] = {
        "flight": args.flight, "model": args.out, "plot": plot, "name": name, "order": b.order, "n_zeros": len(b.num) - 1,
        "chosen_by": ident.chosen_by, "num": list(b.num), "den": list(b.den), "poles": _cplx(b.poles),
        "zeros": _cplx(b.zeros), "dc_gain": b.dc_gain, "vaf_estimation_pct": b.vaf_estimation_pct,
        "vaf_validation_pct": b.vaf_validation_pct, "samples": len(data.u_deg), "dt_s": data.dt_s,
        "trend_offset_deg": b.trend[0], "trend_rate_deg_s": b.trend[1],
        "aileron_source": data.aileron_source, "actuator_lag_s": lag, "trend": bool(any(b.trend)),
        "warnings": warnings, "choice": choice_lines, "controller": kind,
        "orders": [{"order": s.order, "zeros": s.n_zeros, "vaf_estimation_pct": s.vaf_estimation_pct,
                    "vaf_validation_pct": s.vaf_validation_pct} for s in ident.scores],
        "truth": ({"label": truth_label, **cmp} if cmp is not None else None), "notes": data.notes,
        "seconds": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"identified {name}: order {b.order}, {len(b.num) - 1} zero(s) ({ident.chosen_by})")
        for s in ident.scores:
            print(f"  order {s.order}, {s.n_zeros} zero(s): VAF {s.vaf_estimation_pct:8.3f} % estimation  "
                  f"{s.vaf_validation_pct:8.3f} % held out")
        print(f"  num {[round(float(x), 6) for x in b.num]}")
        print(f"  den {[round(float(x), 6) for x in b.den]}")
        print(f"  poles {_fmt_c(b.poles)}")
        print(f"  zeros {_fmt_c(b.zeros)}")
        print(f"  DC gain {b.dc_gain:.5g} deg/deg")
        if cmp is not None:
            print(f"  against {truth_label}: max {cmp['max_gain_error_db']:.3f} dB, "
                  f"{cmp['max_phase_error_deg']:.3f} deg over {BAND_RAD_S[0]}-{BAND_RAD_S[1]} rad/s")
        for line in choice_lines:
            print(f"  {line}")
        for note in data.notes:
            print(f"  note: {note}")
        for w in warnings:
            print(f"identify: warning: {w}", file=sys.stderr)
        print(f"wrote {args.out}" + (f" and {plot}" if plot else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
