"""``--model``: the design steps on a model other than the thesis's G(s) (a model file or f16-lateral).

The thesis's numbers belong to thesis-roll, so on another model the steps report our figures alone
(the thesis column is empty). Steps ``model`` (poles, zeros, DC gain, open-loop step, Bode) and
``pi`` (the PI by the rule that reproduces pidtune on thesis-roll, with P and PID beside it, margins
and the closed-loop step of the true roll) apply to any stable model, and so does ``limit`` (the
least undershoot any controller can reach, :mod:`tools.report.step_limit`). The other steps reproduce the
thesis's FFC design, whose compensator parameters (a1, a2, b1, b2, L) and reference values are
specific to thesis-roll: they say so and are refused for another model.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from importlib.resources import files
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

from protocol.modelfile import (
    BUILTIN_MODEL_NAMES,
    BUILTIN_MODEL_PACKAGE,
    ModelFile,
    StateSpaceModel,
    is_model_path,
    parse_model_text,
)
from tools.design.analysis import is_stable, loop_margins, step_metrics
from tools.design.pi import TUNING_RULE, pi_tf, tune_pi
from tools.design.pid import P_RULE, PID_RULE, tune_p, tune_pid

from ._result import Options, Progress, Row, StepResult

__all__ = ["FILE_STEPS", "load_model", "model_tf", "run_model", "run_pi"]

FILE_STEPS = ("model", "pi", "limit")
"""The steps that apply to any model (the others are the thesis's FFC design on thesis-roll)."""


def load_model(value: str) -> ModelFile:
    """A built-in name or a path to a model file, read and validated (ModelFileError, OSError)."""
    if not is_model_path(value) and value in BUILTIN_MODEL_NAMES:
        text = (files(BUILTIN_MODEL_PACKAGE) / f"{value}.toml").read_text(encoding="utf-8")
        return parse_model_text(text, source=f"builtin:{value}")
    with open(value, encoding="utf-8") as f:
        return parse_model_text(f.read(), source=value)


def model_tf(mf: ModelFile) -> ct.TransferFunction:
    """Roll angle [deg] per aileron [deg] of a model file, as python-control's transfer function."""
    num, den = mf.roll_tf()
    return ct.tf(list(num), list(den))


def _label(mf: ModelFile) -> str:
    return f"{mf.name} ({mf.source})" if mf.source else mf.name


def _t_grid(g: ct.TransferFunction) -> np.ndarray:
    p = np.atleast_1d(g.poles())
    slow = float(np.min(np.abs(p.real[p.real < 0]))) if np.any(p.real < 0) else 0.1
    return np.linspace(0.0, min(600.0, max(20.0, 8.0 / slow)), 3001)


def run_model(mf: ModelFile, opts: Options, progress: Progress) -> StepResult:
    """Step ``model`` on a model file: poles, zeros, DC gain, open-loop step."""
    t0 = time.perf_counter()
    g = model_tf(mf)
    res = StepResult("model", f"Model {_label(mf)}: roll angle per aileron, poles, zeros, DC gain")
    src = mf.source or "model file"
    if isinstance(mf.model, StateSpaceModel):
        m = mf.model
        res.rows.append(Row("state-space order (file)", float(len(m.A)), None, "", src))
        res.rows.append(Row("roll channel order (minimal)", float(len(mf.roll_tf()[1]) - 1), None, "", src,
                            f"aileron input {m.aileron!r} -> roll output {m.roll!r}"))
    for p in np.sort_complex(np.atleast_1d(g.poles())):
        res.rows.append(Row("pole", complex(p), None, "rad/s", src))
    z = np.sort_complex(np.atleast_1d(g.zeros()))
    for zz in z:
        res.rows.append(Row("zero" + (" (right half plane)" if zz.real > 0 else ""), complex(zz), None, "rad/s", src))
    stable = is_stable(g, tol=-1e-12)
    dc = float(np.real(g.dcgain())) if stable else float("inf")
    res.rows.append(Row("DC gain", dc, None, "deg/deg", src,
                        "negative: positive aileron rolls left" if dc < 0 else ""))
    a = mf.actuator
    res.rows += [Row("actuator lag", a.lag_s, None, "s", src), Row("actuator rate limit", a.rate_deg_s, None, "deg/s", src),
                 Row("actuator limit", a.limit_deg, None, "deg", src)]
    if np.any(z.real > 0):
        zr = float(np.min(z.real[z.real > 0]))
        res.notes.append(f"Right-half-plane zero at {zr:.4g} rad/s: any causal controller's undershoot after a step "
                         f"is at least 0.98/(exp({zr:.4g} ts) - 1) for a 2 % settling time ts.")
    t = _t_grid(g)
    res.series.update(model_file=True, t=t, step=ct.step_response(g, T=t).outputs.ravel(),
                      g_poles=np.atleast_1d(g.poles()), g_zeros=z, g=g, label=_label(mf))
    res.seconds = time.perf_counter() - t0
    progress(f"model: done in {res.seconds:.1f} s")
    return res


def run_pi(mf: ModelFile, opts: Options, progress: Progress) -> StepResult:
    """Step ``pi`` on a model file: the tuning rule's PI (and P, PID), margins, true-roll step."""
    t0 = time.perf_counter()
    g = model_tf(mf)
    res = StepResult("pi", f"PI for {_label(mf)}: the pidtune-like rule, P and PID, margins, closed-loop step")
    src = "ours (" + TUNING_RULE.split(" (")[0] + ")"
    tun = tune_pi(g)
    m = loop_margins(pi_tf(tun.gains) * g)
    cl = ct.feedback(pi_tf(tun.gains) * g, 1)
    info = step_metrics(cl, _t_grid(cl))
    res.rows += [
        Row("PI kp", tun.gains.kp, None, "deg/deg", src, TUNING_RULE),
        Row("PI ki", tun.gains.ki, None, "1/s", src),
        Row("PI gain crossover", tun.crossover_rad_s, None, "rad/s", src),
        Row("PI phase margin", m.phase_margin_deg, None, "deg", src),
        Row("PI gain margin", m.gain_margin, None, "-", src),
        Row("PI delay margin", m.delay_margin_s, None, "s", src),
    ]
    for k, u in (("RiseTime", "s"), ("SettlingTime", "s"), ("Overshoot", "%"), ("Undershoot", "%"),
                 ("FinalValue", "")):
        res.rows.append(Row(f"PI step (true roll): {k}", info[k], None, u, "python-control step_info"))
    progress("pi: tuning P and PID")
    variants = [("PI (ours)", pi_tf(tun.gains), TUNING_RULE)]
    for name, fn, rule in (("P (ours)", tune_p, P_RULE), ("PID (ours)", tune_pid, PID_RULE)):
        try:
            variants.append((name, fn(g).gains.tf(), rule))
        except ValueError as exc:
            res.notes.append(f"{name}: {exc}")
    table = []
    t = _t_grid(cl)
    steps = {}
    for name, c, rule in variants:
        mm = loop_margins(c * g)
        cc = ct.feedback(c * g, 1)
        ii = step_metrics(cc, t)
        steps[name] = ct.step_response(cc, T=t).outputs.ravel()
        table.append({"controller": name, "rise_s": ii["RiseTime"], "settling_s": ii["SettlingTime"],
                      "undershoot_pct": ii["Undershoot"], "overshoot_pct": ii["Overshoot"],
                      "final_value": ii["FinalValue"], "pm_deg": mm.phase_margin_deg, "gm_db": mm.gain_margin_db,
                      "delay_margin_s": mm.delay_margin_s, "rule": rule})
    res.tables["p_pi_pid"] = table
    res.series.update(model_file=True, t=t, steps=steps, loop=pi_tf(tun.gains) * g, label=_label(mf))
    res.seconds = time.perf_counter() - t0
    progress(f"pi: done in {res.seconds:.1f} s")
    return res


def file_figures(r: StepResult, out: Path, plt: Any, save: Callable[[Any, Path, str], str]) -> list[tuple[str, str]]:
    """Figures of :func:`run_model` / :func:`run_pi` results (called by :mod:`tools.report.figures`)."""
    s = r.series
    if r.step == "model":
        fig, ax = plt.subplots(1, 3, figsize=(14, 4))
        ax[0].plot(s["t"], s["step"])
        ax[0].set_xlabel("time [s]")
        ax[0].set_ylabel("roll angle [deg] per deg of aileron")
        ax[0].set_title("open-loop aileron step")
        ax[1].plot(s["g_poles"].real, s["g_poles"].imag, "x", ms=10, label="poles")
        ax[1].plot(s["g_zeros"].real, s["g_zeros"].imag, "o", mfc="none", ms=10, label="zeros")
        ax[1].axvline(0, color="k", lw=0.8)
        ax[1].set_xlabel("Re [rad/s]")
        ax[1].set_ylabel("Im [rad/s]")
        ax[1].set_title("poles and zeros")
        ax[1].legend(fontsize=8)
        w = np.geomspace(1e-2, 1e2, 800)
        h = np.asarray(s["g"](1j * w), dtype=complex).ravel()
        ax[2].semilogx(w, 20 * np.log10(np.abs(h)))
        ax[2].set_xlabel("frequency [rad/s]")
        ax[2].set_ylabel("|roll / aileron| [dB]")
        ax[2].set_title("Bode magnitude")
        for a in ax:
            a.grid(True, alpha=0.3)
        fig.suptitle(s["label"])
        return [(save(fig, out, "model_file.png"), f"Open-loop step, poles and zeros, Bode magnitude of {s['label']}.")]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, y in s["steps"].items():
        ax.plot(s["t"], y, label=name)
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("TRUE roll / reference")
    ax.set_title(f"closed-loop step on {s['label']}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return [(save(fig, out, "pi_file_step.png"), f"Closed-loop unit steps of P, PI and PID on {s['label']}.")]
