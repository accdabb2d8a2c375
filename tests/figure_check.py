"""What every saved figure must show: labelled axes with units, a legend for more than one curve,
no legend entry for a curve the limits leave off the picture unless it says so."""

from __future__ import annotations

import re

import pytest

_UNIT = re.compile(r"\[[^\]]+\]|\([^)]+\)")


def _is_colorbar(ax) -> bool:
    return getattr(ax, "_colorbar", None) is not None or ax.get_label() == "<colorbar>"


def _data_artists(ax) -> list:
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
    return lines + [c for c in ax.collections if len(getattr(c, "get_offsets", list)())] + list(ax.patches) + list(ax.images)


def _xlabel(ax) -> str:
    if ax.get_xlabel():
        return ax.get_xlabel()
    for sib in ax.get_shared_x_axes().get_siblings(ax):
        if sib.get_xlabel():
            return sib.get_xlabel()
    return ""


def figure_problems(fig, name: str) -> list[str]:
    from tools.plots import _visible

    out = []
    for i, ax in enumerate(fig.get_axes()):
        if _is_colorbar(ax):
            if not _UNIT.search(ax.get_ylabel() or ax.get_xlabel() or ""):
                out.append(f"{name} axes {i}: colorbar without a label with units")
            continue
        arts = _data_artists(ax)
        if not arts:
            continue
        where = f"{name} axes {i} ({ax.get_title()!r})"
        for axis, text in (("x", _xlabel(ax)), ("y", ax.get_ylabel())):
            if not text:
                out.append(f"{where}: no {axis} label")
            elif not _UNIT.search(text):
                out.append(f"{where}: {axis} label {text!r} has no unit in brackets or parentheses")
        curves = [a for a in arts if a not in ax.patches or len(ax.patches) < 3]  # histogram bars count once
        if len(curves) > 1 and ax.get_legend() is None:
            out.append(f"{where}: {len(curves)} things drawn and no legend")
        leg = ax.get_legend()
        if leg is not None:
            labels = {t.get_text() for t in leg.get_texts()}
            for ln in ax.get_lines():
                lab = ln.get_label()
                if lab in labels and not lab.endswith("(off scale)") and not _visible(ln):
                    out.append(f"{where}: legend lists {lab!r}, which is off the picture")
    return out


@pytest.fixture
def saved_figures(monkeypatch):
    """Every figure saved while the test runs, checked as it is saved: a list of (file name, problems)."""
    from matplotlib.figure import Figure

    seen: list[tuple[str, list[str]]] = []
    original = Figure.savefig

    def checked(self, fname, *args, **kwargs):
        name = str(fname).rsplit("/", 1)[-1]
        seen.append((name, figure_problems(self, name)))
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checked)
    return seen
