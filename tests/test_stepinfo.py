"""tools.logs.stepinfo.step_info against python-control's own step_info, figure for figure.

The summaries of flights compute their step figures without importing python-control (2 CPU s);
they must still be python-control's (and so MATLAB stepinfo's) figures. Off the easy case too:
overshoot, a non-minimum-phase dip, a negative step, noise, a response that never settles, one
that is settled from the first sample, a coarse and an uneven grid, other thresholds and limits.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from tools.logs.stepinfo import step_info

KEYS = ("RiseTime", "SettlingTime", "SettlingMin", "SettlingMax", "Overshoot", "Undershoot", "Peak", "PeakTime",
        "SteadyStateValue")


def _responses() -> list[tuple[str, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 20.0, 1001)
    out = []
    for zeta in (0.2, 0.5, 0.7, 1.0, 2.0):
        _, y = ct.step_response(ct.tf([1.0], [1.0, 2 * zeta, 1.0]), T=t)
        out.append((f"second order zeta {zeta}", t, y))
    _, y = ct.step_response(ct.tf([-1.0, 1.0], [1.0, 1.4, 1.0]), T=t)  # a right-half-plane zero: the dip first
    out.append(("non-minimum phase", t, y))
    _, y = ct.step_response(ct.tf([-2.5], [1.0, 1.0]), T=t)
    out.append(("negative gain", t, y))
    _, y = ct.step_response(ct.tf([1.0], [1.0, 0.6, 1.0]), T=t)
    out.append(("noisy", t, y + rng.normal(0.0, 0.01, t.size)))
    out.append(("still oscillating", t, 1.0 - np.cos(2.0 * t) * 0.5))
    out.append(("settled from the start", t, np.ones_like(t)))
    tc = np.linspace(0.0, 20.0, 41)
    _, y = ct.step_response(ct.tf([1.0], [1.0, 0.8, 1.0]), T=tc)
    out.append(("coarse grid", tc, y))
    tu = np.sort(rng.uniform(0.0, 20.0, 500))
    tu[0] = 0.0
    out.append(("uneven grid", tu, 1.0 - np.exp(-tu) * (1.0 + 0.3 * np.sin(3 * tu))))
    return out


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.mark.parametrize("threshold,limits", [(0.02, (0.1, 0.9)), (0.05, (0.1, 0.9)), (0.02, (0.05, 0.95))])
@pytest.mark.parametrize("name,t,y", _responses(), ids=lambda v: v if isinstance(v, str) else "")
def test_the_same_figures_as_python_control(name: str, t: np.ndarray, y: np.ndarray, threshold: float,
                                            limits: tuple[float, float]) -> None:
    for yfinal in (float(y[-1]), float(np.mean(y[-20:])), 1.0 if y[-1] > 0 else -2.5):
        want = ct.step_info(y, T=t, yfinal=yfinal, SettlingTimeThreshold=threshold, RiseTimeLimits=limits)
        got = step_info(y, t, yfinal, settling_threshold=threshold, rise_limits=limits)
        assert set(got) == set(KEYS)
        bad = {k: (got[k], want[k]) for k in KEYS if not _same(got[k], float(want[k]))}
        assert not bad, f"{name}, yfinal {yfinal}: {bad}"


def test_a_response_that_never_rises_fails_as_python_control_does() -> None:
    t = np.linspace(0.0, 5.0, 50)
    y = -0.5 * t  # runs away from a positive final value: no 10 % crossing
    with pytest.raises(IndexError):
        ct.step_info(y, T=t, yfinal=1.0)
    with pytest.raises(IndexError):
        step_info(y, t, 1.0)


def test_what_it_refuses_is_said() -> None:
    t = np.linspace(0.0, 1.0, 10)
    with pytest.raises(ValueError, match="samples"):
        step_info(np.ones(9), t, 1.0)
    for bad in (0.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="finite and non-zero"):
            step_info(np.ones(10), t, bad)


def test_a_flight_summary_does_not_import_python_control() -> None:
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from tools.logs.metrics import step_metrics\n"
            "t = np.linspace(0, 10, 501); y = 30 * (1 - np.exp(-t))\n"
            "m = step_metrics(t, y, 30.0)\n"
            "assert m['rise_time_s'] > 0, m\n"
            "print('control' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
