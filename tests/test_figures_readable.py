"""Every figure the tools save is readable: axes labelled with units, a legend for more than one curve,
no legend entry for a curve that is off the picture unless it says so; limits drawn where they bind;
engagements drawn apart. Checked on each figure as it is saved (Figure.savefig intercepted)."""

from __future__ import annotations

import json

import numpy as np
from figure_check import saved_figures  # noqa: F401  (the fixture)

from tools.design.cli import main as design_main
from tools.logs.analyze import main as analyze_main


def _assert_readable(seen, expect):
    names = [n for n, _ in seen]
    assert set(expect) <= set(names), names
    problems = [p for _n, ps in seen for p in ps]
    assert not problems, "\n".join(problems)


def test_design_all_figures_are_readable(saved_figures, tmp_path):  # noqa: F811
    assert design_main(["all", "--quick", "--samples", "300", "--out", str(tmp_path)]) == 0
    _assert_readable(saved_figures, ["model_transfer_functions.png", "model_poles_zeros.png", "pi_step.png",
                                     "pi_nyquist_locus.png", "ffc_L_sweep_step.png", "ffc_L_sweep_sine.png",
                                     "ffc_references.png", "ffc_nyquist_locus.png", "compensator_true_roll.png",
                                     "robustness_histograms.png", "noise.png", "frontier.png",
                                     "frontier_responses.png"])


def test_sitl_and_analyze_figures_are_readable_and_draw_the_aileron_limit(saved_figures, tmp_path, monkeypatch):  # noqa: F811
    """A lockstep flight through the sitl command in this process (so its figure is checked), then
    analyze of its recording. The wrong-sign gain saturates the aileron: the limit must be drawn."""
    import matplotlib.pyplot as plt

    from tools import sitl

    drawn = {}
    real_close = plt.close

    def keep(fig=None):  # look at the figures before they are closed
        if fig is not None and hasattr(fig, "axes"):
            for ax in fig.axes:
                drawn.setdefault(id(fig), []).append(
                    (ax.get_ylabel(), [ln.get_label() for ln in ax.get_lines()], [ln.get_ydata() for ln in ax.get_lines()]))
        return real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    out = tmp_path / "run"
    # the envelope releases a wrong-sign gain (companion exit 4), so sitl reports a failed flight
    assert sitl.main(["--controller", "pi", "--param", "kp=-0.5", "--duration", "15", "--out", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["step"]["true_roll"]["verdict"] == "diverged"
    assert analyze_main([summary["mcap"], "--out", str(tmp_path / "an"), "--quiet"]) == 0
    _assert_readable(saved_figures, ["flight.png", "roll.png", "aileron.png", "timing.png"])
    aileron_axes = [a for axes in drawn.values() for a in axes if a[0].startswith("aileron [deg]")]
    assert len(aileron_axes) == 2  # flight.png and aileron.png
    for _ylabel, labels, ys in aileron_axes:
        i = next(k for k, lab in enumerate(labels) if lab.startswith("aileron limit"))
        assert np.allclose(np.abs(ys[i]), 21.5, atol=1e-9)  # the companion's default aileron limit [deg]
        # the envelope releases this flight after well under a second at the limit: a saturation
        # mark is drawn only where the figure code finds one worth marking
        assert any(lab.startswith("saturated") for lab in labels) or summary["companion"]["envelope"]["breaches"]
