"""Step ``limit``: the least undershoot any controller can reach for each settling time (the LP), beside Middleton.

Options (``python -m tools design limit --model M --amplitude DEG --preview S``): the plant (a
built-in model or any model file, integrating ones included), the step, and how long before the
step the aileron may start (0: causal). First the least settling time the actuator allows (any
undershoot); on a minimum-phase plant, which no zero forces to undershoot, that and the least
settling time with none are the answer. Otherwise the table covers settling times 6-25 s on
thesis-roll (each controller's true-roll point placed against it as "N x the limit") and multiples
of the least settling time on any other model.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocol.modelfile import is_model_path
from tools.design.causal_limit import (
    SETTLING_TIMES_S,
    LimitProblem,
    has_rhp_zero,
    least_settling_time,
    limit_pct_at,
    problem_at,
    solve_limit,
)
from tools.design.limits import rhp_real_zeros, undershoot_bound
from tools.design.models import roll_tf

from ._result import Options, Progress, Row, StepResult

__all__ = ["run", "LimitRow", "ISSUE_FIGURES", "render"]

ISSUE_FIGURES = {8.0: 23.5, 10.0: 12.6, 12.0: 7.1, 15.0: 3.2, 18.0: 1.45, 22.0: 0.5}
"""The round-one LP's figures (issue 11: ZOH 0.1 s, 70 s horizon, 30 deg step): ts [s] -> [%]."""


@dataclass(frozen=True)
class LimitRow(Row):
    """A row of the limit table: its JSON carries ``settling_s`` and ``undershoot_pct`` too."""

    settling_s: float = math.nan
    undershoot_pct: float = math.nan
    middleton_pct: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        """JSON-able, with the curve's point."""
        return {**super().as_dict(), "settling_s": self.settling_s, "undershoot_pct": self.undershoot_pct,
                "middleton_pct": self.middleton_pct}


def _controller_points(progress: Progress) -> list[dict[str, Any]]:
    """Each controller's true-roll step figures on thesis-roll (30 deg; design-level, not a flight)."""
    import control as ct

    from companion.ff2dof import FF2DOFParams, build_ff2dof
    from companion.registry import LINEAR_KINDS
    from tools.design.analysis import step_metrics
    from tools.design.feedforward import simulate_ff2dof

    from ._kinds import kind_true_roll

    t = np.linspace(0.0, 150.0, 7501)
    points: list[dict[str, Any]] = []
    for kind in LINEAR_KINDS:
        tr = kind_true_roll(kind)
        if abs(tr.dcgain() - 1.0) > 0.05:
            points.append({"controller": kind.value, "settling_s": math.nan, "undershoot_pct": math.nan,
                           "limit_pct": math.nan, "x_the_limit": math.nan, "note": "does not track the reference"})
            continue
        info = step_metrics(tr, t)
        points.append({"controller": kind.value, "settling_s": info["SettlingTime"],
                       "undershoot_pct": info["Undershoot"], "note": "python-control, continuous"})
    progress("limit: ff-2dof offline at 50 Hz (ZOH plant)")
    ctl = build_ff2dof(FF2DOFParams(), 0.02)
    sim = simulate_ff2dof(ctl, 61.0, lambda tt: math.radians(30.0) if tt >= 1.0 else 0.0)
    k0 = int(round(1.0 / 0.02))
    yn = sim["y"][k0:] / math.radians(30.0)
    info = ct.step_info(yn, T=sim["t"][k0:] - 1.0, SettlingTimeThreshold=0.02)
    points.append({"controller": "ff-2dof", "settling_s": float(info["SettlingTime"]),
                   "undershoot_pct": float(info["Undershoot"]), "note": "discrete loop at 50 Hz, ZOH plant"})
    for p in points:
        if "limit_pct" not in p:
            p["limit_pct"] = limit_pct_at(p["settling_s"])
            p["x_the_limit"] = p["undershoot_pct"] / p["limit_pct"] if math.isfinite(p["limit_pct"]) else math.nan
    return points


LP_TOLERANCE = 1e-7
"""HiGHS's primal feasibility tolerance (scipy's default) [of the step]: a least undershoot below it
is no undershoot the LP can tell from none."""


LEAST_TIME_FACTORS: tuple[float, ...] = (1.0, 1.1, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0)
"""On a model other than thesis-roll the table's settling times are these multiples of the least
settling time the actuator allows (the thesis's 6-25 s belong to its slow G(s))."""


def _round_up(ts: float) -> float:
    """``ts`` [s] rounded up to 0.01 s (0.1 s from 10 s): a settling time the LP met stays one it meets,
    since the least undershoot falls as the settling time grows."""
    if not math.isfinite(ts):
        return ts
    q = 100.0 if ts < 10.0 else 10.0
    return math.ceil(ts * q - 1e-9) / q


def _plant(model: str) -> tuple[tuple[float, ...], tuple[float, ...], Any, str]:
    """``(num, den, actuator, where the actuator comes from)`` of a built-in model or a model file."""
    from protocol.modelfile import DEFAULT_ACTUATOR

    if is_model_path(model):
        from .plantfile import load_model

        mf = load_model(model)
        num, den = mf.roll_tf()
        return tuple(num), tuple(den), mf.actuator, "the model file's actuator"
    g = roll_tf(model)
    return (tuple(float(v) for v in g.num[0][0]), tuple(float(v) for v in g.den[0][0]), DEFAULT_ACTUATOR,
            "the Table 2.1.2 actuator")


def run(opts: Options, progress: Progress) -> StepResult:
    """Compute the step (see the module docstring)."""
    import control as ct

    t0 = time.perf_counter()
    model = getattr(opts, "model", "thesis-roll")
    amplitude = float(getattr(opts, "amplitude_deg", 30.0))
    preview = float(getattr(opts, "preview_s", 0.0))
    what = "causal" if preview == 0.0 else f"with {preview:g} s of preview"
    res = StepResult("limit", f"The limit ({what}): least true-roll undershoot per settling time, {model}, "
                              f"{amplitude:g} deg step")
    num, den, act, act_from = _plant(model)
    base = LimitProblem(num=num, den=den, amplitude_deg=amplitude, preview_s=preview,
                        aileron_limit_deg=act.limit_deg, rate_limit_deg_s=act.rate_deg_s, time_constant_s=act.lag_s)
    integrating = den[-1] == 0.0
    if num[-1] == 0.0 and not integrating:
        raise ValueError(f"{model} has a zero at s = 0: no aileron holds a step at rest, so no step settles")
    if not integrating and abs(amplitude * den[-1] / num[-1]) > act.limit_deg:
        u_deg = abs(amplitude * den[-1] / num[-1])
        raise ValueError(f"--amplitude {amplitude:g}: {model} holds it with {u_deg:.3g} deg of aileron at rest "
                         f"(DC gain {num[-1] / den[-1]:.4g}), more than its {act.limit_deg:g} deg limit: no step that "
                         f"large settles; at most {act.limit_deg * abs(num[-1] / den[-1]):.3g} deg")
    lps: dict[float, Any] = {}

    def solve(ts: float) -> Any:
        ts = round(float(ts), 3)
        if ts not in lps:
            lps[ts] = solve_limit(problem_at(base, ts), ts)
        return lps[ts]

    def pct(ts: float) -> float:
        return float(solve(ts).undershoot_pct)

    rhp = has_rhp_zero(num)
    t_min = math.nan
    nominal = model == "thesis-roll" and amplitude == 30.0 and preview == 0.0
    if not nominal or not rhp:  # the nominal table is at 6-25 s, above its least time (a 45 deg step cannot settle in 6 s)
        progress("limit: the least settling time the actuator allows (a bisection over the LP)")
        t_min = _round_up(least_settling_time(pct, math.inf if rhp else 0.0))
        res.rows.append(Row(f"least settling time, {'any' if rhp else 'no'} undershoot", t_min, None, "s",
                            f"LP (HiGHS), {act_from}",
                            f"|aileron| <= {act.limit_deg:g} deg, {act.rate_deg_s:g} deg/s, {act.lag_s:g} s lag"
                            + ("; an integrating plant (a pole at s = 0)" if integrating else "")))
    actuator_note = (f"{act_from} ({act.lag_s:g} s lag, |aileron| <= {act.limit_deg:g} deg, |rate| <= "
                     f"{act.rate_deg_s:g} deg/s on the command)")
    if not rhp:
        zeros = np.roots(np.trim_zeros(np.asarray(num, float), "f"))
        res.notes.append(f"{model} is minimum phase (zeros: {', '.join(f'{z:.4g}' for z in zeros) or 'none'}): "
                         "no right-half-plane zero forces undershoot, so there is no such limit; the same LP gives "
                         f"the least 2 % settling time of a {amplitude:g} deg step through {actuator_note}, "
                         f"the fastest response the actuator allows: {t_min:.3g} s with no undershoot.")
        res.series.update(model=model, curve=None, least_time_s=t_min)
        res.seconds = time.perf_counter() - t0
        return res
    zs = rhp_real_zeros(ct.tf(list(num), list(den)))
    z = float(zs[0]) if zs.size else math.nan
    if model == "thesis-roll":
        settling = SETTLING_TIMES_S[::4] if opts.quick else SETTLING_TIMES_S
    else:
        factors = LEAST_TIME_FACTORS[::2] if opts.quick else LEAST_TIME_FACTORS
        settling = tuple(_round_up(t_min * k) for k in factors) if math.isfinite(t_min) else ()
    curve = []
    for i, ts in enumerate(settling, 1):
        progress(f"limit: LP {i}/{len(settling)} at ts = {ts:g} s")
        sol = solve(ts)
        mid = 100.0 * float(undershoot_bound(ts, z)) if math.isfinite(z) else math.nan
        curve.append((ts, sol.undershoot_pct, mid, sol))
    res.rows.append(Row("slow real RHP zero", z, None, "rad/s", "roots of the numerator"))
    for ts, pct_, mid, sol in curve:
        ratio = pct_ / mid if mid > 0 else math.nan
        issue = ISSUE_FIGURES.get(ts) if nominal else None
        res.rows.append(LimitRow(f"limit at ts = {ts:g} s", pct_, issue, "%",
                                 "issue 11 (round-one LP)" if issue is not None else "LP (HiGHS)",
                                 f"{sol.status}; {ratio:.2f} x Middleton ({mid:.3g} %)" + (
                                     "; at HiGHS's feasibility tolerance (1e-7 of the step): none within it"
                                     if 0.0 <= pct_ < 100.0 * LP_TOLERANCE else ""),
                                 settling_s=ts, undershoot_pct=pct_, middleton_pct=mid))
    res.tables["limit"] = [{"settling_s": ts, "undershoot_pct": p, "middleton_pct": mid,
                            "lp_over_middleton": p / mid if mid > 0 else math.nan} for ts, p, mid, _ in curve]
    points: list[dict[str, Any]] = []
    if nominal:
        points = _controller_points(progress)
        res.tables["controllers_against_the_limit"] = points
    sampling = ("zero-order hold at 0.1 s, 70 s horizon" if model == "thesis-roll" else
                "zero-order hold at 0.1 s from 5 s of settling time, 0.05 s from 0.5 s, 0.02 s below; the horizon "
                "five time constants of the slowest pole after the settling time, 10-70 s")
    res.notes += [
        f"The LP is over the aileron command sequence itself ({sampling}), through G(s) behind {actuator_note}: "
        "minimise U such that y >= -U everywhere, |y - 1| <= 0.02 after ts, the plant at rest at its final value at "
        "the end (for an integrating plant: the integrator holding the roll, the aileron back at 0). Every "
        "controller, whatever its structure, produces one such sequence: none does better.",
        "Middleton's bound 0.98 / (exp(z ts) - 1) ignores the actuator; the LP sits above it everywhere, furthest at "
        "short settling times where the aileron limit binds.",
        "The optimum is bang-bang; ff-2dof flies a smoothed version (total-variation penalty) under a stricter rate "
        "model (the lag's own rate within the limit) so that the plant does what its model predicts.",
    ]
    if model != "thesis-roll":
        res.notes.append(f"The settling times are {', '.join(f'{k:g}' for k in LEAST_TIME_FACTORS)} x the least "
                         f"settling time the actuator allows ({t_min:.3g} s, with any undershoot).")
    if preview > 0.0:
        res.notes.append(f"With {preview:g} s of preview the aileron may start that long before the step (a planned "
                         "manoeuvre): the right-half-plane zero's cost falls by orders of magnitude.")
    res.series.update(model=model, curve=[(ts, p, mid) for ts, p, mid, _ in curve], points=points, z=z,
                      preview=preview, amplitude=amplitude, least_time_s=t_min,
                      example={ts: (sol.t_s, sol.u * amplitude, sol.y) for ts, _p, _m, sol in curve
                               if ts in ((8.0, 15.0) if model == "thesis-roll" else settling[1:2] + settling[-2:-1])})
    res.seconds = time.perf_counter() - t0
    progress(f"limit: done in {res.seconds:.1f} s")
    return res


def render(r: StepResult, out: Path) -> list[tuple[str, str]]:
    """The limit curve with every controller's point, and two optimal aileron sequences."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = r.series
    if not s.get("curve"):
        return []
    ts = np.array([c[0] for c in s["curve"]])
    lim = np.array([c[1] for c in s["curve"]])
    mid = np.array([c[2] for c in s["curve"]])
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.semilogy(ts, lim, "k-o", ms=4, label="the limit (LP over the aileron sequence)")
    ax.semilogy(ts, mid, "k--", lw=1, label="Middleton's bound 0.98/(exp(z ts) - 1)")
    ax.semilogy(ts, 2 * lim, ":", color="grey", lw=1, label="2 x the limit")
    for p in s.get("points", []):
        if math.isfinite(p["settling_s"]) and math.isfinite(p["undershoot_pct"]):
            ax.semilogy([p["settling_s"]], [p["undershoot_pct"]], "o", ms=8,
                        label=f"{p['controller']}: {p['settling_s']:.1f} s, {p['undershoot_pct']:.1f} % "
                              f"({p['x_the_limit']:.1f} x)")
    ax.set_xlabel("2 % settling time ts [s]")
    ax.set_ylabel("true-roll undershoot [% of the step]")
    prev = s.get("preview", 0.0)
    ax.set_title(f"{s['model']}, {s['amplitude']:g} deg step: the least undershoot for each settling time"
                 + ("" if not prev else f" ({prev:g} s preview)"), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    f1 = "limit_curve.png"
    fig.savefig(out / f1, dpi=110)
    plt.close(fig)
    out_figs = [(f1, "The least true-roll undershoot any controller can reach for each 2 % settling time (the LP, "
                     "black) above Middleton's bound (dashed), with every controller's true-roll point (design-level "
                     "figures; ff-2dof from its discrete loop at 50 Hz).")]
    if s.get("example"):
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for ts_, (t, u, y) in s["example"].items():
            ax[0].step(t[:-1], u, where="post", label=f"ts = {ts_:g} s")
            ax[1].plot(t, y, label=f"ts = {ts_:g} s")
        ax[0].set_ylabel("aileron [deg]")
        ax[1].set_ylabel("roll [of the step]")
        ax[1].set_xlabel("time after the step [s]")
        ax[1].axhspan(0.98, 1.02, color="grey", alpha=0.2, label="2 % band")
        for a in ax:
            a.grid(True, alpha=0.3)
            a.legend(fontsize=8)
        ax[0].set_title("The optimal (bang-bang) aileron and its roll", fontsize=10)
        fig.tight_layout()
        f2 = "limit_sequences.png"
        fig.savefig(out / f2, dpi=110)
        plt.close(fig)
        out_figs.append((f2, "The LP's optimal aileron sequences and their roll responses at two settling times."))
    return out_figs
