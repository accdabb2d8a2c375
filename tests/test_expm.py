"""The numpy matrix exponential (:mod:`protocol.expm`) against scipy's and against extended precision.

The oracle is ``scipy.linalg.expm`` on every matrix the flights exponentiate, captured where they
call it: the plant's models at its internal step, ff-2dof's and the planner's sampled models, the
model check's, the controllers of every kind sampled by a zero-order hold. Tolerance: 1e-14 of the
largest entry (45 ulp; measured worst 2.6e-15, 12 ulp, on thesis-roll behind its lag at 0.5 s).
Both scipy's Pade and this Taylor polynomial leave a few ulp of rounding, doubled by each squaring;
these matrices need at most five. On random matrices up to 1-norm 50 (eight squarings) scipy's own
error reaches 9e-13 (measured against the extended-precision evaluation below), so there the
oracle is an evaluation in np.longdouble (64-bit mantissa), to 1e-13 (measured worst 6e-14).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

import protocol.sampling
from companion import _ff2dof_tables as ff2dof_tables
from companion.controller import ControllerKind, ControllerSpec, build_controller
from companion.design.models import AILERON_TIME_CONSTANT_S, Model, roll_model
from companion.design.realise import DiscretisationMethod, discretise
from companion.model_check import discrete_model
from companion.planner import PlannerSettings, model_zoh
from companion.registry import LINEAR_KINDS, kind_name
from plantsim.dynamics import Simulation, SimulationConfig
from plantsim.models import ModelKind
from protocol.expm import expm
from protocol.modelfile import BUILTIN_MODEL_NAMES
from protocol.sampling import zoh_siso

FLIGHT_RTOL = 1e-14
RANDOM_RTOL = 1e-13
EXTENDED = np.finfo(np.longdouble).eps < 1e-18  # x86-64: 80-bit; elsewhere often a double


def _flight_matrices() -> dict[str, np.ndarray]:
    """Every argument the flight code passes to the exponential, by where it comes from."""
    seen: dict[str, np.ndarray] = {}
    label = [""]

    def record(m: np.ndarray) -> np.ndarray:
        seen[f"{label[0]}#{len(seen)}"] = np.array(m)
        return expm(m)

    mp = pytest.MonkeyPatch()
    mp.setattr(protocol.sampling, "expm", record)
    try:
        for kind in ModelKind:  # the plant: its internal step (1 ms) and a coarse one
            for h in (0.001, 0.01):
                label[0] = f"plant-{kind.value}-{h:g}"
                Simulation(SimulationConfig(model=kind, max_internal_step_s=h), seed=1).step(0.01, 0.0, 0.02)
        for name in BUILTIN_MODEL_NAMES:  # the same aircraft from their model files, with their actuators
            label[0] = f"plant-file-{name}"
            Simulation(SimulationConfig(model=f"protocol/models/{name}.toml"), seed=1).step(0.01, 0.0, 0.02)
        label[0] = "ff-2dof"
        build_controller(ControllerSpec(ControllerKind.FF_2DOF), 0.02)
        label[0] = "ff-2dof-gp"
        zoh_siso(np.asarray(ff2dof_tables.GP_NUM_PER_BETA), ff2dof_tables.PLANT_DEN, 0.02)
        for m in Model:
            rm = roll_model(m)
            for dt in (0.02, PlannerSettings().dt_s, 0.5):  # the plan's loop, its planner's period, coarse
                label[0] = f"plan-{m.value}-{dt:g}"
                model_zoh(rm.num, rm.den, dt, AILERON_TIME_CONSTANT_S)
                label[0] = f"model-check-{m.value}-{dt:g}"
                discrete_model(m, dt)
            for kind in LINEAR_KINDS:
                label[0] = f"zoh-{kind_name(kind)}-{m.value}"
                cont = build_controller(ControllerSpec(kind, model=m.value), 0.02).realisation.continuous_abcd
                discretise(cont, 0.02, DiscretisationMethod.ZOH)
    finally:
        mp.undo()
    return seen


FLIGHT = _flight_matrices()


def test_the_flights_matrices_were_captured() -> None:
    # the capture saw each source (a refactoring that bypassed protocol.sampling would show here)
    sources = {k.split("#")[0].rsplit("-", 1)[0] for k in FLIGHT}
    assert {"plant-thesis-roll", "plant-f16-lateral", "plan-thesis-roll", "model-check-f16-lateral"} <= sources
    assert any(k.startswith("ff-2dof#") for k in FLIGHT) and any(k.startswith("plant-file-") for k in FLIGHT)


@pytest.mark.parametrize("name", sorted(FLIGHT))
def test_equals_scipy_on_the_flights_matrices(name: str) -> None:
    # oracle: scipy.linalg.expm; 1e-14 of the largest entry (module docstring)
    m = FLIGHT[name]
    want = sla.expm(m)
    got = expm(m)
    assert np.abs(got - want).max() <= FLIGHT_RTOL * np.abs(want).max(), (name, np.abs(got - want).max())


def _expm_extended(m: np.ndarray) -> np.ndarray:
    # the reference: the Taylor series term by term in np.longdouble, scaled to |m / 2^k| <= 1/20
    # (30 terms: truncation below 1e-40) then squared, all in the wider type
    x = m.astype(np.longdouble)
    norm = float(np.abs(x).sum(axis=0).max())
    k = max(0, math.ceil(math.log2(norm / 0.05))) if norm > 0.05 else 0
    x = x / np.longdouble(2.0) ** k
    out = np.eye(m.shape[0], dtype=np.longdouble)
    term = out.copy()
    for j in range(1, 30):
        term = term @ x / np.longdouble(j)
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


@pytest.mark.skipif(not EXTENDED, reason="np.longdouble is no wider than a double here")
@pytest.mark.parametrize("scale", [0.1, 1.0, 5.0, 30.0])
def test_random_matrices_against_extended_precision(scale: float) -> None:
    # oracle: _expm_extended; 1e-13 of the largest entry (module docstring), 1-norms up to ~50
    rng = np.random.default_rng(11)
    for _ in range(100):
        m = rng.standard_normal((6, 6)) * scale / 6.0
        want = _expm_extended(m)
        err = float(np.abs(expm(m) - want).max() / np.abs(want).max())
        assert err <= RANDOM_RTOL, (scale, err)


def _squarings(m: np.ndarray) -> int:
    norm = float(np.abs(m).sum(axis=-2).max())
    return max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0


def test_a_stack_is_each_matrix() -> None:
    # property: a stack is exponentiated at once, each matrix as on its own. A stack shares one
    # scaling (from its largest norm), so a smaller matrix is squared e times more than alone (here
    # up to 5), each squaring doubling its relative rounding: within 2^e * 64 ulp of the largest
    # entry (measured worst 35 * 2^e ulp over 20 such stacks)
    rng = np.random.default_rng(3)
    m = rng.standard_normal((50, 4, 4)) * np.linspace(0.05, 2.0, 50)[:, None, None]
    got = expm(m)
    eps = float(np.finfo(float).eps)
    for k in range(50):
        alone = expm(m[k])
        extra = _squarings(m) - _squarings(m[k])
        assert np.abs(got[k] - alone).max() <= 2.0**extra * 64 * eps * np.abs(alone).max(), k


def test_a_large_stack_against_scipy() -> None:
    # oracle: scipy.linalg.expm on each matrix (as the design tools' batches were checked before the
    # exponential moved here): 200 at once, five with 1-norms of 60-80 that set the stack's scaling
    # (8 squarings) for all, so the others are squared 4-6 times more than alone; 1e-10 relative
    rng = np.random.default_rng(42)
    m = rng.normal(size=(200, 6, 6)) * 0.4
    m[:5] *= 30.0
    want = np.stack([sla.expm(x) for x in m])
    np.testing.assert_allclose(expm(m), want, rtol=1e-10, atol=1e-12 * np.abs(want).max())


def test_exact_cases() -> None:
    # properties: exp(0) = I, and a nilpotent [0 t; 0 0] gives [1 t; 0 1] with no rounding at all
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))
    assert np.array_equal(expm(np.array([[0.0, 0.25], [0.0, 0.0]])), np.array([[1.0, 0.25], [0.0, 1.0]]))
    assert expm(np.zeros((0, 0))).shape == (0, 0)
    # a diagonal matrix: the scalar exponentials, to rounding
    d = np.array([-30.0, -1.0, 0.0, 0.5, 3.0])
    np.testing.assert_allclose(np.diag(expm(np.diag(d))), np.exp(d), rtol=1e-14)
