"""python-control adapters of the flight's realisation (:mod:`companion.design.realise`).

The flight builds its controllers from numpy arrays; the design math, the report and the tests
want the same state spaces as ``control.StateSpace`` objects, and a plant sampled with a
zero-order hold to simulate a loop against.
"""

from __future__ import annotations

from collections.abc import Mapping

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.design.realise import (
    DiscretisationMethod,
    Realisation,
    continuous_arrays,
    discretise,
)

__all__ = ["continuous_ss", "realisation_ss", "zoh_plant"]


def continuous_ss(outputs: Mapping[str, ArrayLike], den: ArrayLike) -> ct.StateSpace:
    """:func:`~companion.design.realise.continuous_arrays` as a ``control.StateSpace`` (outputs
    named after the keys, input ``e``)."""
    return ct.ss(*continuous_arrays(outputs, den), outputs=list(outputs), inputs=["e"])


def realisation_ss(r: Realisation) -> ct.StateSpace:
    """A realisation's continuous state space as a ``control.StateSpace`` (its inputs and outputs named)."""
    return ct.ss(*r.continuous_abcd, inputs=list(r.inputs), outputs=list(r.outputs))


def zoh_plant(plant: ct.TransferFunction, dt_s: float) -> tuple[NDArray[np.float64], ...]:
    """Zero-order-hold discretisation of a SISO plant, ``(A, B, C, D)`` at ``dt_s`` [s].

    This is exact for a piecewise-constant aileron, i.e. what the loop applies. The plant's
    realisation is python-control's; the sampling is the flight's
    (:func:`~companion.design.realise.discretise`).
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in ct.ssdata(ct.ss(plant)))
    return discretise((a, b, c, d), dt_s, DiscretisationMethod.ZOH)
