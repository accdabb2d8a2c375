"""Excitation signals: shapes, timing, defaults, bad options."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.excitation import Excitation, ExcitationKind, default_unit_time_s
from protocol.errors import ConfigError


def _sample(e: Excitation, dt: float = 0.01) -> np.ndarray:
    return np.array([e.value_deg(k * dt) for k in range(int(round(e.duration_s / dt)) + 50)])


def test_3211_levels_and_lengths() -> None:
    e = Excitation("3211", 2.0, duration_s=14.0, unit_time_s=1.0)
    u = _sample(e)
    # oracle: the pattern +3T, -2T, +1T, -1T, 7T rest (unit time 1 s, 0.01 s samples)
    runs = []
    for v in u[:1400]:
        if runs and runs[-1][0] == v:
            runs[-1][1] += 1
        else:
            runs.append([v, 1])
    assert [(v, n) for v, n in runs] == [(2.0, 300), (-2.0, 200), (2.0, 100), (-2.0, 100), (0.0, 700)]
    assert np.all(u[1400:] == 0.0)  # after the duration: trim


def test_repeats_alternate_sign() -> None:
    e = Excitation("doublet", 1.0, duration_s=20.0, unit_time_s=1.0)
    assert e.value_deg(0.5) == 1.0 and e.value_deg(1.5) == -1.0 and e.value_deg(2.5) == 0.0
    assert e.value_deg(4.5) == -1.0 and e.value_deg(5.5) == 1.0  # second period, sign flipped


def test_chirp_amplitude_band_and_fades() -> None:
    e = Excitation("chirp", 3.0, duration_s=60.0, band_rad_s=(0.2, 5.0))
    u = _sample(e)
    assert np.max(np.abs(u)) <= 3.0 + 1e-12
    assert abs(u[0]) < 1e-12 and abs(e.value_deg(59.999)) < 1e-3  # fades in and out
    # property: instantaneous frequency is w0 at the start and w1 at the end
    h = 1e-4
    w = lambda t: (e._chirp_phase(t + h) - e._chirp_phase(t)) / h  # noqa: E731
    assert w(0.0) == pytest.approx(0.2, rel=1e-3) and w(60.0 - h) == pytest.approx(5.0, rel=1e-3)


def test_default_unit_time_for_the_band() -> None:
    # the module's rule: 1.6 / sqrt(0.2 * 5) = 1.6 s, 1.2 s
    assert default_unit_time_s("doublet") == pytest.approx(1.6)
    assert Excitation("3211", 1.0).unit_time_s == pytest.approx(1.2)
    assert "unit time 1.2 s" in Excitation("3211", 1.0).describe()


@pytest.mark.parametrize("kw, option", [({"kind": "sine"}, "--excite"), ({"amplitude_deg": 0.0}, "--amplitude"),
                                        ({"duration_s": -1.0}, "--duration"), ({"unit_time_s": math.nan}, "--unit-time"),
                                        ({"band_rad_s": (5.0, 0.2)}, "--band")])
def test_bad_options_name_the_option(kw, option) -> None:
    args = {"kind": ExcitationKind.DOUBLET, "amplitude_deg": 1.0} | kw
    with pytest.raises(ConfigError) as ei:
        Excitation(**args)
    assert ei.value.option == option
