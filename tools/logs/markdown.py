"""The Markdown summary of a flight analysis (``tools analyze`` prints it and writes it as summary.md)."""

from __future__ import annotations

import math
import os
from typing import Any

from tools.logs.metrics import FIGURES_VALID

SETTLED = frozenset(v.value for v in FIGURES_VALID)
"""Verdicts with a final value (the others' windows end before the response settled)."""

__all__ = ["format_markdown"]


def _f(v: Any, fmt: str = ".2f", unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:{fmt}}{unit}"


def _step_cells(m: dict[str, Any] | None) -> str:
    """verdict | rise | settling | overshoot | undershoot | final: figures only where the verdict makes them valid."""
    m = m or {}
    v = m.get("verdict") or "n/a"
    if m.get("rise_time_s") is None:  # no final value unless it settled (its last value is in the notes)
        final = m.get("final_value") if v in SETTLED else None
        return f"{v} | - | - | - | - | {_f(final, '.4f')}"
    return (f"{v} | {_f(m.get('rise_time_s'))} | {_f(m.get('settling_time_s'))} | {_f(m.get('overshoot_pct'))} | "
            f"{_f(m.get('undershoot_pct'))} | {_f(m.get('final_value'), '.4f')}")


def _legs_table(legs: list[dict[str, Any]], plant: dict[str, Any] | None) -> list[str]:
    """Every change of the reference as its own step, each beside its own limit (``tools.logs.legs``)."""
    if not legs:
        return []
    who = ("the plant flown, " + plant["model"] + (f" x{plant['gain_scale']:g}" if plant.get("gain_scale", 1) != 1 else "")
           if plant and plant.get("known") else "not given: the recording does not say which plant was flown (--plant)")
    L = ["## Legs: each change of the reference as its own step (TRUE roll, in units of the leg's size)", "",
         f"Limits against {who}.", "",
         "| leg | engagement | t [s] | from -> to [deg] | verdict | settling [s] | undershoot [%] | overshoot [%] | "
         "final | from rest | against the limit |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    notes: list[str] = []
    for g in legs:
        m = g.get("true_roll") or {}
        tracked = m.get("verdict") == "tracked"
        settled = m.get("verdict") in SETTLED  # else no final value: the verdict's detail gives the last one
        lim = (g.get("limit") or {}).get("text", "")
        rest = "yes" if g.get("from_rest") else ("no" if "from_rest" in g else "-")
        L.append(f"| {g['index'] + 1} | {g['engagement'] + 1} | {g['t_change_s']:.2f} | {g['from_deg']:.1f} -> "
                 f"{g['to_deg']:.1f} | {m.get('verdict', '-')} | {_f(m.get('settling_time_s'))} | "
                 f"{_f(g.get('undershoot_pct') if tracked else None)} | {_f(m.get('overshoot_pct'))} | "
                 f"{_f(m.get('final_value') if settled else None, '.4f')} | {rest} | {lim} |")
        if not tracked and m.get("verdict_detail"):
            notes.append(f"- leg {g['index'] + 1}: {m['verdict']}: {m['verdict_detail']}")
        if g.get("from_rest") is False and g.get("rest"):
            notes.append(f"- leg {g['index'] + 1}: not from rest: {g['rest']}")
    return L + [""] + (notes + [""] if notes else [])


def format_markdown(report: dict[str, Any], figures: list[str] | None = None) -> str:
    """A short Markdown summary of ``report`` (the JSON form, :meth:`FlightReport.to_dict`, so the
    Markdown and ``--json`` show the same figures)."""
    f = report["file"]
    cfg = report.get("config") or {}
    L: list[str] = [f"# Flight analysis: {os.path.basename(f['path'])}", ""]
    if cfg:
        amp = cfg.get("amplitude_rad")
        amp_deg = _f(math.degrees(amp) if amp is not None else None, 'g')
        what = (f"a planned reference ({cfg['plan_points']} points, up to {amp_deg} deg)" if cfg.get("plan_points")
                else f"reference {cfg.get('reference')} {amp_deg} deg")
        L.append(f"{cfg.get('controller')} on {cfg.get('model')}, {cfg.get('clock')} at {_f(cfg.get('rate_hz'), 'g')} Hz, "
                 f"{what}; {f['messages']} messages over {f['wall_duration_s']:.1f} s wall ({f['source']}).")
        bank = cfg.get("bank_limit_rad")
        if amp is not None and bank and abs(amp) > bank:
            L.append(f"The reference was clipped at +-{math.degrees(bank):g} deg by the bank limit "
                     f"(asked for {math.degrees(amp):g} deg).")
    else:
        L.append(f"{f['messages']} messages over {f['wall_duration_s']:.1f} s wall ({f['source']}).")
    L.append("")
    segs = report.get("segments")
    if segs:
        L += ["## Reference segments (TRUE roll = what ATTITUDE said)", "",
              "| # | engagement | kind | t [s] | level [deg] | signal | verdict | rise [s] | settling [s] | overshoot [%] | undershoot [%] | final (of step) | RMS error [deg] | max error [deg] | aileron max [deg] | saturated [s] |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        notes: list[str] = []
        for s in segs:
            lvl = _f(s.get("level_deg"), ".2f") if "level_deg" in s else "-"
            if "from_level_deg" in s:
                lvl = f"{_f(s['from_level_deg'], '.2f')} -> {lvl}"
            ail = s.get("aileron", {})
            eng = s.get("engagement")
            base = (f"| {s['index']} | {eng + 1 if eng is not None else '-'} | {s['kind']} | "
                    f"{s['t_start_s']:.2f}-{s['t_end_s']:.2f} | {lvl} |")
            tr = s.get("tracking_true_roll", {})
            st = s.get("step") or {}
            L.append(f"{base} true roll | {_step_cells(st.get('true_roll'))} | "
                     f"{_f(tr.get('rms_deg'))} | {_f(tr.get('max_abs_deg'))} | {_f(ail.get('max_abs_deg'))} | {_f(ail.get('saturated_s'))} |")
            if "tracking_augmented" in s:
                ta = s["tracking_augmented"]
                aug_cells = _step_cells(st.get("augmented") or st.get("true_roll"))
                L.append(f"| | | | | | augmented | {aug_cells} | "
                         f"{_f(ta.get('rms_deg'))} | {_f(ta.get('max_abs_deg'))} | | |")
            for sig in ("true_roll", "augmented"):
                m = st.get(sig) or {}
                if "amplitude_deg" in st and m.get("verdict") not in (None, "tracked"):
                    notes.append(f"- segment {s['index']}, {sig.replace('_', ' ')}: {m['verdict']}: {m.get('verdict_detail', '')}")
        L.append("")
        L += _legs_table(report.get("legs") or [], report.get("plant"))
        if notes:
            L += ["Steps that did not track (their shape figures are not quoted):", "", *notes, ""]
        engs = report.get("engagements") or []
        if len(engs) > 1 or (engs and not engs[0].get("completed")):
            L += ["Engagements (each analysed on its own):", ""]
            L += [f"- {e['index'] + 1}: t {e['t_start_s']:.2f}-{e['t_end_s']:.2f} s, {e['controller_steps']} controller steps, "
                  f"ended by {e['ended_by']}" + ("" if e["completed"] else " (released before the run's end)") for e in engs]
            L.append("")
        if report.get("augmented_note"):
            L += [f"Note: {report['augmented_note']}.", ""]
    if report.get("true_roll"):
        tr = report["true_roll"]
        L += [f"True roll (ATTITUDE): {tr['samples']} samples, {tr['min_deg']:.2f} .. {tr['max_deg']:.2f} deg, "
              f"final {tr['final_deg']:.2f} deg.", ""]
    a = report.get("aileron")
    if a:
        L += [f"Aileron: max |{_f(a.get('max_abs_deg'))}| deg (limit {_f(a.get('limit_deg'))}), RMS {_f(a.get('rms_deg'))} deg, "
              f"travel {_f(a.get('travel_deg'), '.1f')} deg, saturated {_f(a.get('saturated_s'))} s "
              f"({_f(100 * a['saturated_fraction'] if a.get('saturated_fraction') is not None else None, '.1f')} %), "
              f"PWM {a.get('pwm_min', 'n/a')}..{a.get('pwm_max', 'n/a')}.", ""]
    tm = report.get("timing")
    if tm:
        L += ["## Loop timing", ""]
        L.append(f"- {tm['ticks']} ticks, {tm['controller_steps']} controller steps, {tm['held_ticks']} held")
        pe = tm.get("period_error", {})
        if pe.get("n"):
            L.append(f"- |period error| p50 {pe['p50_us']:.1f} us, p99 {pe['p99_us']:.1f} us, max {pe['max_us']:.1f} us")
            h = pe["histogram"]
            cells = ", ".join(f"{h['edges_us'][i]}-{h['edges_us'][i + 1] if h['edges_us'][i + 1] is not None else 'inf'}: {n}"
                              for i, n in enumerate(h["counts"]) if n)
            L.append(f"- period error histogram [us]: {cells}")
        else:
            L.append(f"- period error: {pe.get('not_applicable', 'n/a')}")
        if "missed_deadlines" in tm:
            L.append(f"- missed deadlines: {tm['missed_deadlines']}")
        lat = tm.get("latency", {})
        if lat.get("n"):
            L.append(f"- sense-to-send latency p50 {lat['p50_us']:.1f} us, p99 {lat['p99_us']:.1f} us, max {lat['max_us']:.1f} us")
        if tm.get("loop_time_per_wall_s"):
            L.append(f"- {tm['loop_time_s']:.1f} s of loop time in {tm['wall_s']:.2f} s wall ({tm['loop_time_per_wall_s']:.1f}x)")
        L.append("")
    links = report.get("links") or []
    if links:
        L += ["## Links (from the raw frames; gaps = sequence numbers never seen: lost on the link, or not recorded)", "",
              "| dir | sysid | compid | frames | rate [Hz] | gaps | duplicates | gaps [%] |",
              "|---|---|---|---|---|---|---|---|"]
        for k in links:
            L.append(f"| {k['direction']} | {k.get('sysid')} | {k.get('compid')} | {k['frames']} | {_f(k.get('rate_hz'), '.1f')} | "
                     f"{k.get('lost', 'n/a')} | {k.get('duplicates', 'n/a')} | {_f(k.get('loss_pct'), '.3f')} |")
        L.append("")
    msgs = report.get("messages") or {}
    mav = {k: v for k, v in msgs.items() if k.startswith(("mavlink/rx/", "mavlink/tx/")) and not k.startswith("mavlink/raw/")}
    if mav:
        L += ["## Messages", "", "| topic | count | rate [Hz] (wall clock) | rate [Hz] (vehicle time) |", "|---|---|---|---|"]
        for k, v in mav.items():
            L.append(f"| `{k}` | {v['count']} | {_f(v.get('rate_hz'), '.2f')} | {_f(v.get('rate_hz_vehicle_time'), '.2f')} |")
        L.append("")
    rj = report.get("rejected") or {}
    L += ["## Rejected input", ""]
    L.append(f"- recorded rejects: {rj.get('recorded', 0)}" + (f" by reason {rj['by_reason']}" if rj.get("by_reason") else ""))
    if rj.get("unknown_messages"):
        L.append(f"- unknown message ids: {rj['unknown_messages']}")
    if rj.get("link_counters"):
        lc = rj["link_counters"]
        L.append("- companion's link counters: " + ", ".join(f"{k} {v}" for k, v in lc.items()
                                                              if k in ("frames_ok", "rejected", "bad_data", "bad_crc", "bad_signature", "unknown_id", "partial_dropped")))
    L.append("")
    rc = report.get("recording") or {}
    if rc.get("complete") is True:
        L += ["Recording: complete (every tick, frame and ATTITUDE the companion counted is in the file).", ""]
    elif rc.get("complete") is False:
        parts = [f"{v} {k.replace('_', ' ')}" for k, v in rc["missing"].items()]
        L += [f"Recording: INCOMPLETE, missing {', '.join(parts)} that the companion counted (the recorder dropped "
              "them; gaps in our own sent frames' sequence numbers are such drops, not link losses).", ""]
    sh = report.get("shadow")
    if sh:
        L += ["## Dry run: shadow aileron against the servo", ""]
        L.append(f"- {sh['shadow_ticks']} shadow ticks (nothing was sent); compared with {sh['servo']} "
                 f"(roll channel RC{sh['roll_channel']}) at {sh.get('samples', 0)} servo samples")
        if sh.get("samples"):
            L.append(f"- servo - shadow: RMS {_f(sh['error_rms_us'], '.1f')} us ({_f(sh.get('error_rms_deg'))} deg), "
                     f"max |{_f(sh['error_max_abs_us'], '.0f')}| us ({_f(sh.get('error_max_abs_deg'))} deg), "
                     f"mean {_f(sh['error_mean_us'], '.1f')} us")
            L.append(f"- servo {sh['servo_range_us'][0]:.0f}..{sh['servo_range_us'][1]:.0f} us, shadow "
                     f"{sh['shadow_range_us'][0]:.0f}..{sh['shadow_range_us'][1]:.0f} us")
        L += [f"- verdict: {sh['verdict']}", ""]
    ev = report.get("events") or {}
    if ev:
        L += [f"Events: {ev.get('by_kind')}; engagements {ev.get('engagements')}, failsafes {ev.get('failsafes')}"
              + (f"; ended: {ev['end_reason']}" if ev.get("end_reason") else "") + ".", ""]
    if report.get("unknown"):
        L += ["## Not known from this file", ""] + [f"- {u}" for u in report["unknown"]] + [""]
    if figures:
        L += ["## Figures", ""] + [f"![{os.path.basename(p)}]({os.path.basename(p)})" for p in figures] + [""]
    return "\n".join(L)
