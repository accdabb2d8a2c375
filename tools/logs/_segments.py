"""Reference segments: a recorded reference split where it changes shape or level.

A segment is a HOLD (constant level), a STEP (a hold entered by a jump from another level: the
samples from the jump on), a RAMP (constant slope) or VARYING (anything else: sines, curves). The
split is found from the samples alone, so it works for any reference shape the companion flies:
a step is one HOLD then one STEP; a square wave alternates STEPs; ``complex`` is a RAMP, a VARYING
offset sine and a HOLD.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

__all__ = ["SegmentKind", "Segment", "segment_reference"]


class SegmentKind(str, Enum):
    HOLD = "hold"
    STEP = "step"
    RAMP = "ramp"
    VARYING = "varying"


@dataclass(frozen=True)
class Segment:
    """Samples ``start:stop`` of the reference; levels [rad] for HOLD and STEP."""

    kind: SegmentKind
    start: int
    stop: int
    level_rad: float | None = None
    from_level_rad: float | None = None  # STEP: the level before the jump

    def __len__(self) -> int:
        return self.stop - self.start


_HOLD, _JUMP, _LINEAR, _CURVED = 0, 1, 2, 3


def _interval_labels(r: np.ndarray, hold_tol: float, slope_rtol: float, jump_ratio: float) -> np.ndarray:
    d = np.diff(r)
    ad = np.abs(d)
    lab = np.full(d.size, _CURVED, dtype=np.int8)
    hold = ad <= hold_tol
    lab[hold] = _HOLD
    # a jump: a change much larger than both neighbouring changes (a step edge, a square-wave edge)
    left = np.concatenate(([0.0], ad[:-1]))
    right = np.concatenate((ad[1:], [0.0]))
    jump = ~hold & (ad > jump_ratio * np.maximum(np.maximum(left, right), hold_tol))
    lab[jump] = _JUMP
    # constant slope: equal to a moving neighbour's change within slope_rtol
    same_left = np.concatenate(([False], np.abs(d[1:] - d[:-1]) <= slope_rtol * ad[1:]))
    same_right = np.concatenate((np.abs(d[1:] - d[:-1]) <= slope_rtol * ad[:-1], [False]))
    moving_left = np.concatenate(([False], ~hold[:-1]))
    moving_right = np.concatenate((~hold[1:], [False]))
    linear = ~hold & ~jump & ((same_left & moving_left) | (same_right & moving_right))
    lab[linear] = _LINEAR
    return lab


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """(label, start, stop) runs of equal labels."""
    if labels.size == 0:
        return []
    edges = np.nonzero(np.diff(labels))[0] + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [labels.size]))
    return [(int(labels[a]), int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def _slope_breaks(d: np.ndarray, start: int, stop: int, rtol: float) -> list[int]:
    """Samples in ``start + 1:stop`` of a straight run where the slope changes (sample ``i`` ends
    interval ``d[i - 1]``): where one ramp of a plan meets the next at another slope."""
    out = []
    for i in range(max(start + 1, 2), stop):
        if abs(d[i - 1] - d[i - 2]) > rtol * max(abs(d[i - 1]), abs(d[i - 2])) and i - 1 > start:
            out.append(i)
    # a corner sample is itself a straight interval with each neighbour: keep only the first of a pair
    # and none that leaves a ramp of one sample at the end (the corner where a ramp meets a hold)
    return [b for k, b in enumerate(out) if (k == 0 or b - out[k - 1] > 1) and stop - b >= 2]


def _same_slope(d: np.ndarray, p: Segment, s: Segment, rtol: float) -> bool:
    """Whether ramp ``s`` goes on at ramp ``p``'s slope (one run split by a relabelling, not a
    corner): ``p``'s last interval against the one into ``s``'s first sample."""
    if p.stop < 2 or s.start < 1:
        return True
    dp, ds = float(d[p.stop - 2]), float(d[s.start - 1])
    return abs(ds - dp) <= rtol * max(abs(ds), abs(dp))


def segment_reference(
    r: np.ndarray,
    *,
    hold_tol: float | None = None,
    slope_rtol: float = 1e-6,
    jump_ratio: float = 10.0,
    min_len: int = 5,
) -> list[Segment]:
    """Split reference samples ``r`` [rad] into segments of one shape each.

    Parameters
    ----------
    r
        Reference samples, one per controller step; non-finite samples take the previous value.
    hold_tol
        Largest change between samples that still counts as constant [rad] (default 1e-12 of the
        reference's scale: the companion's references are exactly constant where they hold).
    slope_rtol
        Relative change of slope that still counts as a ramp.
    jump_ratio
        A change this many times larger than both neighbouring changes is a jump.
    min_len
        RAMP runs shorter than this [samples] inside a curve are part of the curve (a sine's
        inflection looks straight for a sample or two); curved runs this short at the end of a
        ramp are part of the ramp (the corner where a clipped ramp meets its hold).

    Returns
    -------
    list of Segment
        Covering ``0:len(r)`` in order, without gaps.
    """
    r = np.asarray(r, dtype=float).copy()
    n = r.size
    if n == 0:
        return []
    bad = ~np.isfinite(r)
    if bad.all():
        return [Segment(SegmentKind.VARYING, 0, n)]
    if bad.any():
        idx = np.where(~bad, np.arange(n), 0)
        np.maximum.accumulate(idx, out=idx)
        r = r[idx]
        if bad[0]:
            r[: int(np.argmax(~bad))] = r[int(np.argmax(~bad))]
    if n == 1:
        return [Segment(SegmentKind.HOLD, 0, 1, float(r[0]))]
    scale = max(float(np.max(np.abs(r))), 1e-6)
    tol = 1e-12 * scale if hold_tol is None else hold_tol
    lab = _interval_labels(r, tol, slope_rtol, jump_ratio)
    # short straight stretches inside a curve belong to the curve
    runs = _runs(lab)
    for i, (kind, a, b) in enumerate(runs):
        prev_k = runs[i - 1][0] if i > 0 else None
        next_k = runs[i + 1][0] if i + 1 < len(runs) else None
        if kind == _LINEAR and b - a < min_len and _CURVED in (prev_k, next_k):
            lab[a:b] = _CURVED
        elif kind == _CURVED and b - a < min_len and _LINEAR in (prev_k, next_k) and _CURVED not in (prev_k, next_k):
            lab[a:b] = _LINEAR  # the corner where a ramp meets a hold (a clipped last step)
    # sample j >= 1 takes the label of interval j-1; sample 0 starts whatever follows it
    samples = np.empty(n, dtype=np.int8)
    samples[1:] = lab
    samples[0] = lab[0] if lab[0] != _JUMP else _HOLD
    # a jump straight into motion opens the moving stretch that follows it
    for jump in np.nonzero(samples == _JUMP)[0]:
        if jump + 1 < n and samples[jump + 1] in (_LINEAR, _CURVED):
            samples[jump] = samples[jump + 1]
    segs: list[Segment] = []
    j = 0
    while j < n:
        k = int(samples[j])
        stop = j + 1
        if k == _JUMP:  # the jump sample and the hold that follows it
            while stop < n and samples[stop] == _HOLD:
                stop += 1
            segs.append(Segment(SegmentKind.STEP, j, stop, float(r[j]), float(r[j - 1])))
            j = stop
            continue
        while stop < n and samples[stop] == k:
            stop += 1
        if k == _HOLD:
            segs.append(Segment(SegmentKind.HOLD, j, stop, float(r[j])))
        elif k == _LINEAR:  # one ramp per slope: a plan's corner between two slopes starts another
            a = j
            for b in _slope_breaks(np.diff(r), j, stop, slope_rtol):
                segs.append(Segment(SegmentKind.RAMP, a, b))
                a = b
            segs.append(Segment(SegmentKind.RAMP, a, stop))
        else:
            segs.append(Segment(SegmentKind.VARYING, j, stop))
        j = stop
    # merge neighbours of the same moving kind (split by a relabelled run; ramps of one slope) and
    # equal-level holds
    d = np.diff(r)
    merged: list[Segment] = []
    for s in segs:
        if merged:
            p = merged[-1]
            same_moving = s.kind is p.kind and (s.kind is SegmentKind.VARYING or (
                s.kind is SegmentKind.RAMP and _same_slope(d, p, s, slope_rtol)))
            same_hold = s.kind is SegmentKind.HOLD and p.kind in (SegmentKind.HOLD, SegmentKind.STEP) and s.level_rad == p.level_rad
            if same_moving or same_hold:
                merged[-1] = Segment(p.kind, p.start, s.stop, p.level_rad, p.from_level_rad)
                continue
        merged.append(s)
    return merged
