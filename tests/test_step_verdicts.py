"""Step verdicts: a figure is a verdict plus numbers; shape figures only where the verdict makes them valid.

Oracles are closed forms: a first-order lag 1 - exp(-t/tau) enters the 2 % band at tau ln 50; a gain
of 0.5 settles at half the step; exp(t/5) grows without bound; a sustained oscillation never settles.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tools.logs.metrics import SHAPE_KEYS, Verdict, format_step, no_step, step_metrics

T = np.arange(0.0, 60.0, 0.02)  # a 50 Hz loop, 60 s window


def test_first_order_lag_tracks_with_its_closed_form_settling_time():
    tau = 2.0
    m = step_metrics(T, 0.5 * (1 - np.exp(-T / tau)), 0.5)
    assert m["verdict"] == Verdict.TRACKED.value
    # 2 % settling of 1 - exp(-t/tau): tau ln 50 = 7.824 s (against its own final value, 1 - exp(-30) = 1)
    assert m["settling_time_s"] == pytest.approx(tau * math.log(50), abs=0.02)
    assert m["final_value"] == pytest.approx(1.0, abs=1e-6)
    assert format_step(m).startswith("tracked: rise")


def test_half_gain_settles_off_the_reference():
    m = step_metrics(T, 0.5 * (1 - np.exp(-T)), 1.0)
    assert m["verdict"] == Verdict.OFF_REFERENCE.value
    assert m["steady_state_error"] == pytest.approx(0.5, abs=1e-6)
    assert m["figures_against"] == "own final value"
    assert "steady-state error 50.0 %" in m["verdict_detail"]


def test_growing_response_is_diverged_and_quotes_no_shape_figure():
    y = -(np.exp(T / 20.0) - 1.0)  # the wrong way, growing
    m = step_metrics(T, y, 1.0)
    assert m["verdict"] == Verdict.DIVERGED.value
    assert all(m[k] is None for k in SHAPE_KEYS)
    assert "as_if_settled" in m  # what step_info would say, kept apart, not as the figures
    text = format_step(m)
    assert text.startswith("DIVERGED") and "rise" not in text.split(";")[0]


def test_cut_short_is_released_early_else_not_settled():
    t = T[T <= 3.0]
    y = 1 - np.exp(-t / 5.0)
    assert step_metrics(t, y, 1.0, ended_early=True)["verdict"] == Verdict.RELEASED_EARLY.value
    assert step_metrics(t, y, 1.0)["verdict"] == Verdict.NOT_SETTLED.value


def test_sustained_oscillation_does_not_settle():
    m = step_metrics(T, 1.0 + 0.3 * np.sin(T), 1.0)
    assert m["verdict"] == Verdict.NOT_SETTLED.value
    assert m["rise_time_s"] is None


def test_too_short_and_no_step():
    assert step_metrics(T[:2], T[:2], 1.0)["verdict"] == Verdict.TOO_SHORT.value
    assert no_step()["verdict"] == Verdict.NO_STEP.value


def test_noisy_measurement_is_judged_on_an_average_and_says_so():
    """1.5 % (of the step) white noise on the lag: sample by sample it never stays in 2 %; averaged it
    tracks, and the settling time stays near tau ln 50 (within the averaging window)."""
    tau = 2.0
    rng = np.random.default_rng(0)
    y = 1 - np.exp(-T / tau) + rng.normal(0.0, 0.015, T.size)
    m = step_metrics(T, y, 1.0)
    assert m["verdict"] == Verdict.TRACKED.value and m["smoothed_samples"] > 1
    assert m["noise_pct"] == pytest.approx(1.5, rel=0.1)
    assert m["settling_time_s"] == pytest.approx(tau * math.log(50), abs=0.02 * m["smoothed_samples"])
    assert "moving average" in format_step(m)
