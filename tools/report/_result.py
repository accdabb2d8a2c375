"""What a design step returns: comparison rows (ours, the thesis's, the difference), tables, notes, figure data."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Row", "StepResult", "Options", "Progress", "to_jsonable", "fmt", "dumps"]

Progress = Callable[[str], None]
"""``progress(text)``: a line of progress for stderr (the steps never print)."""


@dataclass(frozen=True)
class Options:
    """Options shared by the steps.

    Attributes
    ----------
    samples : int
        Monte-Carlo samples per box.
    seed : int
        Seed of every random draw.
    quick : bool
        Smaller searches and fewer samples (tests, a first look); the report says so.
    model : str
        The plant of the ``limit`` step (``thesis-roll`` or ``f16-lateral``).
    amplitude_deg : float
        The reference step of the ``limit`` step [deg].
    preview_s : float
        How long before the step the ``limit`` step's aileron may start [s] (0: causal).
    """

    samples: int = 10_000
    seed: int = 0
    quick: bool = False
    model: str = "thesis-roll"
    amplitude_deg: float = 30.0
    preview_s: float = 0.0


@dataclass(frozen=True)
class Row:
    """One figure set beside the thesis's.

    Attributes
    ----------
    quantity : str
        What it is.
    ours : float, complex or str
        Our value.
    thesis : float, complex, str or None
        The thesis's printed value (None when it prints none).
    unit : str
    source : str
        Where the thesis's value is printed (table, equation, figure) or where ours comes from.
    note : str
        Why they differ, when they do.
    """

    quantity: str
    ours: float | complex | str
    thesis: float | complex | str | None = None
    unit: str = ""
    source: str = ""
    note: str = ""

    @property
    def diff(self) -> float | complex | None:
        """``ours - thesis`` when both are numbers (complex for poles and zeros)."""
        num = (int, float, complex, np.number)
        if isinstance(self.ours, num) and isinstance(self.thesis, num) and not isinstance(self.ours, bool):
            a, b = complex(self.ours), complex(self.thesis)
            if a.imag == 0.0 and b.imag == 0.0:
                return a.real - b.real
            return a - b
        return None

    @property
    def rel_diff_pct(self) -> float | None:
        """``100 |ours - thesis| / |thesis|`` (signed for real values) when the thesis's is not 0."""
        d = self.diff
        if d is None or self.thesis in (None, 0) or isinstance(self.thesis, str):
            return None
        scale = abs(complex(self.thesis))
        return 100.0 * (d / scale if isinstance(d, float) else abs(d) / scale)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able."""
        return {"quantity": self.quantity, "ours": self.ours, "thesis": self.thesis, "diff": self.diff,
                "rel_diff_pct": self.rel_diff_pct, "unit": self.unit, "source": self.source, "note": self.note}


@dataclass
class StepResult:
    """The outcome of one step.

    Attributes
    ----------
    step : str
        Its name (``model``, ``pi``, ...).
    title : str
    rows : list of Row
        Our numbers beside the thesis's.
    tables : dict of str to list of dict
        Further tables, each a list of rows with the same keys.
    notes : list of str
        Plain statements (errata, traps, what a number means).
    series : dict of str to Any
        Figure data (arrays); not part of the JSON output.
    seconds : float
        Wall time of the step [s].
    """

    step: str
    title: str
    rows: list[Row] = field(default_factory=list)
    tables: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    series: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary (no figure data)."""
        return to_jsonable({"step": self.step, "title": self.title, "rows": [r.as_dict() for r in self.rows],
                            "tables": self.tables, "notes": self.notes, "seconds": self.seconds})


def to_jsonable(x: Any) -> Any:
    """numpy scalars and arrays to plain Python, complex to ``[re, im]``, non-finite floats to strings."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (complex, np.complexfloating)):
        c = complex(x)
        return [to_jsonable(c.real), to_jsonable(c.imag)]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else str(v)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def fmt(v: Any, digits: int = 4) -> str:
    """A number to ``digits`` significant digits (complex as ``a +- bj``), anything else as str."""
    if v is None:
        return ""
    if isinstance(v, (complex, np.complexfloating)):
        c = complex(v)
        if abs(c.imag) < 1e-12 * max(1.0, abs(c)):
            return fmt(c.real, digits)
        return f"{fmt(c.real, digits)} {'+' if c.imag >= 0 else '-'} {fmt(abs(c.imag), digits)}j"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            return "inf" if f > 0 else ("-inf" if f < 0 else "nan")
        if f == 0.0:
            return "0"
        if abs(f) >= 1e5 or abs(f) < 1e-3:
            return f"{f:.{digits - 1}e}"
        return f"{f:.{digits}g}"
    return str(v)


def dumps(results: list[StepResult]) -> str:
    """The JSON text of one or several steps."""
    body = [r.as_dict() for r in results]
    return json.dumps(body[0] if len(body) == 1 else body, indent=2)
