"""Every change of the reference judged as its own step (a "leg"), and each beside its own limit.

A leg starts where the reference jumps (a step) or starts to ramp, and runs until the next such
change, the end of its engagement or the end of the flight. It has its own size (the new level
minus the level before), verdict and shape figures (:func:`tools.logs.metrics.step_metrics` on the
TRUE roll over the leg's window, relative to the level before and normalised by the size), and its
undershoot counts the samples the preview let the aileron act before the change (the wrong-way
roll a planned step costs shows before it).

"x the limit" (:func:`against_limit`) compares a leg with the least any controller can do on the
plant that was flown (:class:`Plant`), for that leg's size and preview, at the leg's own settling
time: only where that limit is defined, i.e. the plant flown is known and has a linear model, and
the leg started at rest (the limit is that of a step from rest); otherwise the entry says why not.
For a plant with a right-half-plane zero the limit is the least undershoot at the leg's settling
time (the LP of :mod:`tools.design.causal_limit`); for a minimum-phase plant, which needs no
undershoot, it is the least settling time the actuator allows at the leg's own undershoot, found by
bisection over the same LP ("x the least time").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tools.logs._segments import SegmentKind, segment_reference
from tools.logs.metrics import (
    DRY_RUN_DETAIL,
    FIGURES_VALID,
    Engagement,
    Verdict,
    control_arrays,
    engagements,
    is_dry_run,
    no_step,
    step_metrics,
)

__all__ = ["Plant", "plant_problem", "plant_from_config", "recorded_preview_s", "flight_legs", "legs_of", "against_limit",
           "attach_limits", "least_time_s", "leg_limit_pct", "format_legs", "REST_WINDOW_S"]

BAND = 0.02
"""The settling band of every leg (2 % of its size), as :func:`step_metrics`' default."""
REST_WINDOW_S = 1.0
"""A leg started at rest when, over this long before the aileron could first act for it (the change,
less its preview), the roll stayed within the band around the level before and the aileron moved
less than :data:`REST_AILERON_DEG`."""
REST_AILERON_DEG = 0.5


# -- the plant flown ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Plant:
    """The plant a flight flew, as its limit needs it.

    Attributes
    ----------
    model : str
        A built-in model (``thesis-roll``, ``f16-lateral``), a model file's path, or a plant with
        no linear model (``jsbsim:c172p``).
    gain_scale : float
        The plant's gain against its model (``plantsim --gain-scale``).
    known : bool
        False when the model is only the controller's design model, taken from the recording: the
        recording does not say which plant was flown, so no limit is quoted against it.
    """

    model: str
    gain_scale: float = 1.0
    known: bool = True

    @property
    def label(self) -> str:
        return self.model + (f" x{self.gain_scale:g}" if self.gain_scale != 1.0 else "")


@functools.lru_cache(maxsize=32)
def _linear(model: str) -> tuple[tuple[float, ...], tuple[float, ...], float, float, float] | str:
    """``(num, den, aileron limit [deg], rate limit [deg/s], lag [s])`` of ``model``, or why there is none."""
    from protocol.modelfile import is_model_path

    if model.startswith("jsbsim:"):
        return f"{model} is a nonlinear JSBSim aircraft: no linear model to compute a limit on"
    if is_model_path(model):
        from plantsim.models import load_model_file
        from protocol.errors import ConfigError

        try:
            mf = load_model_file(model)
        except ConfigError as exc:
            return f"the model file cannot be read ({exc})"
        num, den = mf.roll_tf()
        a = mf.actuator
        return tuple(num), tuple(den), a.limit_deg, a.rate_deg_s, a.lag_s
    from companion.design.models import (
        AILERON_LIMIT_DEG,
        AILERON_RATE_LIMIT_DEG_S,
        AILERON_TIME_CONSTANT_S,
        roll_model,
    )

    try:
        m = roll_model(model)
    except ValueError as exc:
        return str(exc)
    return m.num, m.den, AILERON_LIMIT_DEG, AILERON_RATE_LIMIT_DEG_S, AILERON_TIME_CONSTANT_S


def plant_problem(plant: Plant) -> str | None:
    """Why ``plant`` names no plant at all (unknown name, unreadable model file), or None. A plant
    without a linear model (JSBSim) is a plant: its legs say why they have no limit."""
    from protocol.modelfile import is_model_path

    if plant.model.startswith("jsbsim:"):
        return None
    lin = _linear(plant.model)
    if isinstance(lin, str) and (is_model_path(plant.model) or "unknown model" in lin):
        return lin
    return None


def plant_from_config(cfg: dict[str, Any] | None) -> Plant | None:
    """The controller's design model from a recording's configuration, marked as not known to be the
    plant flown (:attr:`Plant.known` False); None without one."""
    model = (cfg or {}).get("model")
    return Plant(str(model), 1.0, known=False) if model else None


def recorded_preview_s(cfg: dict[str, Any] | None) -> float:
    """The controller's look-ahead on the reference [s] from a recording's configuration (as
    :attr:`companion.config.CompanionConfig.effective_preview_s` decides it)."""
    from companion.config import DEFAULT_PLAN_PREVIEW_S

    cfg = cfg or {}
    v = cfg.get("preview_s")
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return DEFAULT_PLAN_PREVIEW_S if cfg.get("reference_plan") and cfg.get("controller") == "ff-2dof" else 0.0


# -- the legs -------------------------------------------------------------------------------------
def _rest(t: np.ndarray, y: np.ndarray, ail: np.ndarray | None, e0: int, i_act: int, from_rad: float,
          size_rad: float, preview_s: float) -> tuple[bool, str]:
    """Whether the roll was at rest at the level before, when the aileron could first act for the leg."""
    t_act = float(t[i_act])
    # the samples before the aileron could act (at an engagement's first sample, that sample's roll)
    lo = int(np.searchsorted(t[e0:], t_act - REST_WINDOW_S, "left")) + e0
    sel = slice(lo, i_act) if i_act > lo else slice(i_act, i_act + 1)
    yy = y[sel]
    off = float(np.max(np.abs(yy - from_rad))) / abs(size_rad) if yy.size else math.inf
    if off > BAND:
        return False, (f"the roll was {100 * off:.1f} % of the leg's size away from the level before "
                       f"{'when its preview began' if preview_s > 0 else 'at the change'} (still moving)")
    if ail is not None and i_act > lo:
        a = ail[sel][np.isfinite(ail[sel])]
        if a.size > 1 and float(np.ptp(a)) > REST_AILERON_DEG:
            return False, f"the aileron was still moving ({float(np.ptp(a)):.1f} deg over the last {REST_WINDOW_S:g} s)"
    return True, "at rest"


def legs_of(c: dict[str, np.ndarray], engs: list[Engagement], preview_s: float = 0.0) -> list[dict[str, Any]]:
    """The legs of a flight's control arrays ``c`` over its engagements ``engs`` (see the module docstring).

    Each leg: ``index``, ``engagement``, ``kind`` (``step`` or ``ramp``), ``t_change_s`` (where the
    reference left the old level), ``t_level_s`` (where it reached the new one), ``t_end_s`` (the
    window's end), ``from_deg``, ``to_deg``, ``size_deg``, ``preview_s`` (what the controller could
    use for this leg: its preview, cut by the engagement's start), ``from_rest`` and ``rest`` (why
    not), ``window_end``, ``true_roll`` (the verdict and shape figures), ``undershoot_pct`` (the
    leg's: the step window's, or the larger wrong-way roll before the change while the preview let
    the aileron act), ``pre_action_undershoot_pct``.
    """
    t = np.asarray(c["t_s"], float)
    r = np.asarray(c["reference_rad"], float)
    y = np.asarray(c["roll_rad"], float)
    ail = np.asarray(c["aileron_deg"], float) if "aileron_deg" in c else None
    dry = is_dry_run(c)
    legs: list[dict[str, Any]] = []
    for e in engs:
        segs = segment_reference(r[e.start:e.stop])
        starts = [k for k, s in enumerate(segs)
                  if (s.kind is SegmentKind.STEP and s.level_rad != s.from_level_rad) or s.kind is SegmentKind.RAMP]
        changes: list[tuple[int, int, int, float, float]] = []  # (start, level reached, window stop, from, to)
        for j, k in enumerate(starts):
            s = segs[k]
            a = s.start + e.start
            stop = (segs[starts[j + 1]].start + e.start) if j + 1 < len(starts) else e.stop
            # a VARYING segment (a sine, a curve) ends the leg's window: it is no step
            for s2 in segs[k + 1:(starts[j + 1] if j + 1 < len(starts) else len(segs))]:
                if s2.kind is SegmentKind.VARYING:
                    stop = s2.start + e.start
                    break
            frm = float(r[a - 1]) if a > e.start else float(s.from_level_rad or 0.0)
            if s.kind is SegmentKind.STEP:
                reached, to = a, float(s.level_rad if s.level_rad is not None else r[a])
            else:
                reached = s.stop + e.start - 1
                to = float(r[min(reached, stop - 1)])
            changes.append((a, reached, stop, frm, to))
        prev_change: float | None = None
        for j, (a, reached, stop, frm, to) in enumerate(changes):
            size = to - frm
            last = j + 1 == len(changes)
            window_end = ("within the flight" if e.completed else "within the engagement") if last \
                else "before the next change of the reference"
            leg: dict[str, Any] = {
                "index": len(legs), "engagement": e.index,
                "kind": "step" if reached == a else "ramp",
                "t_change_s": float(t[a]), "t_level_s": float(t[reached]), "t_end_s": float(t[stop - 1]),
                "from_deg": math.degrees(frm), "to_deg": math.degrees(to), "size_deg": math.degrees(size),
                "window_end": window_end,
            }
            if abs(size) < 1e-9 or stop - a < 3:
                n = stop - a
                after = f"{n} sample{'s' if n != 1 else ''} after the change"
                if abs(size) < 1e-9:
                    leg["true_roll"] = no_step("the reference came back to the level it left")
                elif last and not e.completed:  # a step the aircraft was released at: it was never flown
                    leg["true_roll"] = no_step(f"the engagement ended {after} ({e.ended_by}): too little of the step to judge",
                                               Verdict.RELEASED_EARLY)
                else:
                    leg["true_roll"] = no_step(f"{'the engagement ended' if last else 'the next change came'} {after}: "
                                               "nothing to judge")
                legs.append(leg)
                prev_change = float(t[a])
                continue
            if dry:
                leg.update(preview_s=0.0, from_rest=False, rest="a dry run", undershoot_pct=None,
                           true_roll=no_step(DRY_RUN_DETAIL, Verdict.NOT_FLOWN))
                legs.append(leg)
                continue
            # what the controller could use: its preview, not before the engagement began
            pv = max(0.0, min(preview_s, float(t[a] - t[e.start])))
            i_act = max(e.start, int(np.searchsorted(t, t[a] - pv - 1e-9, "left")))
            if prev_change is not None and prev_change > float(t[i_act]) - REST_WINDOW_S:
                from_rest, why = False, (f"the previous change was {float(t[a]) - prev_change:.1f} s before"
                                         + (f", inside this leg's {pv:g} s preview" if pv > 0 else ""))
            else:
                from_rest, why = _rest(t, y, ail, e.start, i_act, frm, size, pv)
            early = last and not e.completed
            m = step_metrics(t[a:stop], y[a:stop] - frm, size, ended_early=early, window_end=window_end,
                             interrupted=not last)
            pre = 0.0
            if pv > 0.0 and from_rest and i_act < a:
                pre = max(0.0, -float(np.min((y[i_act:a] - frm) / size))) * 100.0
            und = m.get("undershoot_pct")
            leg.update(preview_s=pv, from_rest=from_rest, rest=why, true_roll=m,
                       pre_action_undershoot_pct=pre if pv > 0.0 else None,
                       undershoot_pct=max(float(und), pre) if und is not None else None)
            legs.append(leg)
            prev_change = float(t[a])
    return legs


def flight_legs(flight: Any, plant: Plant | None = None, *, limits: bool = True,
                preview_s: float | None = None) -> list[dict[str, Any]]:
    """The legs of a recorded flight, each with its limit on ``plant`` (default: the recording's
    design model, not known to be the plant flown, so no limit is quoted; see :func:`attach_limits`)."""
    c = control_arrays(flight)
    if not c or "reference_rad" not in c:
        return []
    cfg = flight.config or {}
    legs = legs_of(c, engagements(flight, c), recorded_preview_s(cfg) if preview_s is None else preview_s)
    if limits:
        attach_limits(legs, plant if plant is not None else plant_from_config(cfg))
    return legs


# -- the limit of a leg ---------------------------------------------------------------------------
@functools.lru_cache(maxsize=256)
def _lp(model: str, gain: float, size_deg: float, preview_s: float, ts: float) -> float:
    """The LP's least undershoot [%] at ``ts`` for a step of ``size_deg`` on ``model`` x ``gain``."""
    from tools.design.causal_limit import LimitProblem, problem_at, solve_limit

    lin = _linear(model)
    assert not isinstance(lin, str)
    num, den, lim, rate, lag = lin
    p = LimitProblem(num=tuple(gain * v for v in num), den=den, amplitude_deg=size_deg, preview_s=preview_s,
                     aileron_limit_deg=lim, rate_limit_deg_s=rate, time_constant_s=lag)
    return solve_limit(problem_at(p, ts), ts).undershoot_pct


def leg_limit_pct(plant: Plant, size_deg: float, settling_time_s: float, preview_s: float = 0.0) -> float:
    """The least undershoot [%] any controller reaches on ``plant`` for a step of ``size_deg`` from rest,
    known ``preview_s`` ahead, settling in ``settling_time_s`` (NaN: none settles that fast)."""
    from tools.design.causal_limit import SETTLING_TIMES_S, limit_pct_at

    nominal = plant.model == "thesis-roll" and plant.gain_scale == 1.0
    if nominal and abs(abs(size_deg) - 30.0) < 1e-9 and preview_s == 0.0 and \
            SETTLING_TIMES_S[0] <= settling_time_s <= SETTLING_TIMES_S[-1]:
        return limit_pct_at(settling_time_s)  # the shipped table (a test recomputes it)
    return _lp(plant.model, plant.gain_scale, float(size_deg), round(float(preview_s), 2),
               round(float(settling_time_s), 1 if settling_time_s >= 5.0 else 2))


def least_time_s(plant: Plant, size_deg: float, undershoot_pct: float, preview_s: float = 0.0,
                 hint_s: float = 10.0) -> float:
    """The least 2 % settling time [s] any controller reaches on ``plant`` for a step of ``size_deg``
    from rest, known ``preview_s`` ahead, undershooting at most ``undershoot_pct``: a bisection over
    the LP (the least undershoot falls as the settling time grows), to 2 % of the time."""
    from tools.design.causal_limit import least_settling_time

    return least_settling_time(lambda ts: leg_limit_pct(plant, size_deg, ts, preview_s), undershoot_pct, hint_s=hint_s)


def against_limit(leg: dict[str, Any], plant: Plant | None, *, least_time: bool | None = None) -> dict[str, Any]:
    """The limit entry of one leg (see the module docstring): ``kind`` (``undershoot``, ``time`` or
    ``none``), ``limit_pct`` / ``x_the_limit`` (undershoot at the leg's settling time),
    ``least_time_s`` / ``x_the_least_time`` (settling time at the leg's undershoot), ``text``.

    ``least_time`` (default: only where the plant is minimum phase) also solves the time ratio on a
    non-minimum-phase plant (a bisection: several LPs).
    """
    nan = math.nan
    out: dict[str, Any] = {"kind": "none", "limit_pct": nan, "x_the_limit": nan}

    def none(why: str) -> dict[str, Any]:
        return out | {"text": f"x the limit: n/a ({why})"}

    m = leg.get("true_roll") or {}
    if plant is None:
        return none("no plant: the recording names no model")
    if not plant.known:
        return none(f"the recording names the controller's design model, {plant.model}, not the plant flown; "
                    "--plant MODEL names it")
    lin = _linear(plant.model)
    if isinstance(lin, str):
        return none(lin)
    if m.get("verdict") != Verdict.TRACKED.value or m.get("settling_time_s") is None:
        return none(f"no settling time: the leg's verdict is '{m.get('verdict', 'no step')}'")
    if not leg.get("from_rest"):
        return none(f"not from rest: {leg.get('rest', '?')}; the limit is that of a step from rest")
    ts = float(m["settling_time_s"])
    if leg.get("kind") == "ramp":  # the limit of a step at the ramp's end, known from the ramp's start on
        ts = max(ts - (leg["t_level_s"] - leg["t_change_s"]), 0.02)
    pv = float(leg.get("preview_s") or 0.0) + (leg["t_level_s"] - leg["t_change_s"])
    und = float(leg.get("undershoot_pct") or 0.0)
    size = float(leg["size_deg"])
    try:
        return _against(out, plant, lin[0], size, ts, und, pv, least_time)
    except ValueError as exc:  # a plant the LP cannot pose (say, no DC gain to hold a step with)
        return none(f"the limit's LP cannot be posed on {plant.label}: {exc}")


def _against(out: dict[str, Any], plant: Plant, num: tuple[float, ...], size: float, ts: float, und: float,
             pv: float, least_time: bool | None) -> dict[str, Any]:
    from tools.design.causal_limit import has_rhp_zero

    what = "the limit" + (f" with {pv:g} s of preview" if pv > 0 else "")
    texts = []
    if has_rhp_zero(num):
        at = leg_limit_pct(plant, size, ts, pv)
        if math.isfinite(at) and at > 0.0:
            out.update(kind="undershoot", limit_pct=at, x_the_limit=und / at)
            texts.append(f"{und / at:.2f} x {what} ({at:.3g} % at {ts:.1f} s)")
        else:
            texts.append(f"x {what}: n/a (no aileron settles a {size:g} deg step in {ts:.1f} s on {plant.label})")
        do_time = bool(least_time)
    else:
        out["kind"] = "time"
        do_time = least_time is not False
    if do_time:
        lt = least_time_s(plant, size, und, pv, hint_s=ts)
        if math.isfinite(lt):
            out.update(least_time_s=lt, x_the_least_time=ts / lt)
            texts.append(f"{ts / lt:.2f} x the least time ({lt:.2f} s at {und:.2g} % undershoot"
                         + (f", {pv:g} s preview" if pv > 0 else "") + ")")
    out["plant"] = plant.label
    out["text"] = "; ".join(texts) + f" on {plant.label}"
    return out


def attach_limits(legs: list[dict[str, Any]], plant: Plant | None, *, least_time: bool | None = None) -> None:
    """Set each leg's ``limit`` (:func:`against_limit`) in place."""
    for leg in legs:
        if "true_roll" in leg:
            leg["limit"] = against_limit(leg, plant, least_time=least_time)


# -- for people -----------------------------------------------------------------------------------
def _n(v: Any, fmt: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}"


def format_legs(legs: list[dict[str, Any]], indent: str = "  ") -> list[str]:
    """A table of the legs for a summary: one row each, then the limit and any verdict sentence."""
    if not legs:
        return []
    head = (f"{'#':>2} {'t [s]':>7} {'from -> to [deg]':>17} {'verdict':<26} {'settling [s]':>12} "
            f"{'undershoot [%]':>14} {'overshoot [%]':>13} {'final':>7}")
    out = [indent + head]
    notes: list[str] = []
    for g in legs:
        m = g.get("true_roll") or {}
        tracked = m.get("verdict") == Verdict.TRACKED.value
        out.append(indent + f"{g['index'] + 1:>2} {g['t_change_s']:>7.2f} {g['from_deg']:>7.1f} -> {g['to_deg']:<6.1f} "
                   f"{m.get('verdict', '-'):<26} {_n(m.get('settling_time_s')):>12} "
                   f"{_n(g.get('undershoot_pct') if tracked else None):>14} {_n(m.get('overshoot_pct')):>13} "
                   f"{_n(m.get('final_value') if Verdict(m.get('verdict', 'no step')) in FIGURES_VALID else None, '.4f'):>7}")
        if not tracked and m.get("verdict_detail"):
            notes.append(f"{indent}   leg {g['index'] + 1}: {m['verdict_detail']}")
        lim = g.get("limit")
        if lim and (tracked or "no settling time" not in lim["text"]):  # else the verdict has said why
            notes.append(f"{indent}   leg {g['index'] + 1}: {lim['text']}")
        if g.get("kind") == "ramp":
            notes.append(f"{indent}   leg {g['index'] + 1}: a ramp, the new level reached at {g['t_level_s']:.2f} s; "
                         "settling counted from the ramp's start")
        if (g.get("pre_action_undershoot_pct") or 0) > 0:
            notes.append(f"{indent}   leg {g['index'] + 1}: {g['pre_action_undershoot_pct']:.2f} % wrong-way roll "
                         f"before the change ({g['preview_s']:g} s preview), counted in its undershoot")
    return out + notes
