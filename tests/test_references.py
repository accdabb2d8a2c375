"""Reference shapes (thesis section 4.4, Appendix A)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.references import (
    COMPLEX_PEAK,
    RAMP_DURATION_S,
    SQUARE_PERIOD_S,
    ReferenceKind,
    reference_rad,
)

A = math.radians(30.0)


def test_kind_values() -> None:
    assert [k.value for k in ReferenceKind] == ["step", "ramp", "sine", "square", "complex"]


@pytest.mark.parametrize("kind", list(ReferenceKind))
def test_zero_before_start_and_scalar_in_scalar_out(kind: ReferenceKind) -> None:
    assert reference_rad(kind, 0.999, A) == 0.0
    assert reference_rad(kind, -5.0, A, start_s=0.0) == 0.0
    assert isinstance(reference_rad(kind, 3.3, A), float)
    t = np.linspace(0, 300, 3001)
    r = reference_rad(kind, t, A)
    assert isinstance(r, np.ndarray) and r.shape == t.shape
    assert np.max(np.abs(r)) <= A + 1e-12
    np.testing.assert_allclose(r[::100], [reference_rad(kind, float(x), A) for x in t[::100]])


def test_step_and_ramp() -> None:
    assert reference_rad("step", 1.0, A) == pytest.approx(A)
    assert reference_rad("ramp", 1.0 + RAMP_DURATION_S / 2, A) == pytest.approx(A / 2)
    assert reference_rad("ramp", 1.0 + 2 * RAMP_DURATION_S, A) == pytest.approx(A)


def test_sine_and_square_follow_appendix_a() -> None:
    # Appendix A: u = sin(k t), k = 1; square pulses of width h = 2 every 2h = 4 s.
    assert reference_rad("sine", 1.0 + math.pi / 2, A) == pytest.approx(A)
    assert reference_rad("sine", 1.0 + math.pi, A) == pytest.approx(0.0, abs=1e-12)
    assert reference_rad("square", 1.5, A) == A
    assert reference_rad("square", 1.0 + 2.5, A) == 0.0
    assert reference_rad("square", 1.0 + SQUARE_PERIOD_S + 0.1, A) == A


def test_complex_is_appendix_a_u_complex_scaled_to_its_peak() -> None:
    # u_complex: 2 t (t < 50), 50 sin(t) + 130 (to ~202.5 s), then 100; peak 180.
    t = np.linspace(0.0, 300.0, 600)
    r = reference_rad("complex", t + 1.0, A)
    raw = np.where(t < 50, 2 * t, np.where(t < 202.5, 50 * np.sin(t) + 130, 100.0))
    np.testing.assert_allclose(r, raw / COMPLEX_PEAK * A, atol=1e-12)
    dense = reference_rad("complex", np.linspace(1.0, 301.0, 300001), A)
    assert np.max(dense) == pytest.approx(A, rel=1e-6)
    assert reference_rad("complex", 1.0 + 280.0, A) == pytest.approx(A * 100 / 180)


def test_bank_limit_clips_and_sign() -> None:
    big = math.radians(60.0)
    assert reference_rad("step", 2.0, big) == pytest.approx(math.radians(45.0))
    assert reference_rad("step", 2.0, -big) == pytest.approx(-math.radians(45.0))
    assert reference_rad("step", 2.0, A, bank_limit_rad=math.radians(10.0)) == pytest.approx(math.radians(10.0))


def test_unknown_kind_and_bad_limit() -> None:
    with pytest.raises(ValueError, match="complex"):
        reference_rad("chirp", 2.0, A)
    with pytest.raises(ValueError, match="bank_limit"):
        reference_rad("step", 2.0, A, bank_limit_rad=-1.0)


@pytest.mark.parametrize("kind", [ReferenceKind.STEP, ReferenceKind.RAMP])
def test_one_time_gives_the_bits_of_the_array_path(kind: ReferenceKind) -> None:
    # oracle: the numpy path (an array of one time); a scalar time of these shapes is computed in floats
    times = [-1.0, 0.0, -0.0, 0.999, 1.0, 1.0 + 1e-12, 2.5, 50.9999, 51.0, 51.0 + 1e-9, 120.0, math.inf, -math.inf,
             math.nan]
    for amp in (0.5235987755982988, -0.4, 0.0, -0.0, 2.0, math.inf, math.nan):
        for bank in (math.radians(45.0), 0.0, 0.3, math.inf):
            for start in (1.0, 0.0, 2.5):
                for t in times:
                    got = reference_rad(kind, t, amp, start_s=start, bank_limit_rad=bank)
                    with np.errstate(invalid="ignore"):  # inf * 0 before the start: NaN, masked out
                        want = reference_rad(kind, np.array([t]), amp, start_s=start, bank_limit_rad=bank)[0]
                    assert type(got) is float
                    assert np.array([got]).tobytes() == np.array([want]).tobytes(), (t, amp, bank, start, got, want)
