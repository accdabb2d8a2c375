"""What every run-time roll controller is: the :class:`RollController` protocol and its :class:`ControlStep`.

A leaf of the flight process (numpy for the state's type only): the registry's entries
(:mod:`companion.registry`) build objects of this protocol, :mod:`companion.controller`'s
:class:`~companion.controller.DiscreteController` and :mod:`companion.ff2dof`'s controller are
two of them, and the pilot steps whichever was built without knowing its kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["ControlStep", "RollController"]


@dataclass(frozen=True)
class ControlStep:
    """One controller step.

    Attributes
    ----------
    u_rad : float
        Aileron command, saturated to +-u_limit_rad, always finite [rad].
    u_unsat_rad : float
        The controller's output before the limit [rad].
    error_rad : float
        True error ``r - y`` [rad] (NaN when the input was not finite).
    augmented_rad : float
        ``y + w`` for kinds with an augmentation ``w`` [rad]; NaN otherwise or for a
        non-finite input.
    terms : dict of str to float
        The signals the kind's registry entry names (its ``terms``), and always
        ``saturated`` and ``held`` (0 or 1).
    """

    u_rad: float
    u_unsat_rad: float
    error_rad: float
    augmented_rad: float
    terms: dict[str, float]
    predicted_rad: float = math.nan
    """What the controller expects the roll to be now [rad] (its model's prediction of the
    aileron it planned, a right-half-plane dip included); NaN for a kind that predicts nothing.
    The envelope judges run-aways against it where it is finite."""

    def __eq__(self, other: object) -> bool:
        """The same step: every value equal, NaN (not computed) equal to NaN in the same place.

        Written out because a dataclass's ``__eq__`` leaves NaN to ``==``: before Python 3.13 it
        compared tuples, where the identity shortcut made a NaN equal itself; from 3.13 on it
        compares field by field and two held steps (NaN error) are never equal.
        """
        if not isinstance(other, ControlStep):
            return NotImplemented
        mine = (self.u_rad, self.u_unsat_rad, self.error_rad, self.augmented_rad)
        theirs = (other.u_rad, other.u_unsat_rad, other.error_rad, other.augmented_rad)
        return (self.terms.keys() == other.terms.keys()
                and all(_same_value(a, b) for a, b in zip(mine, theirs, strict=True))
                and all(_same_value(v, other.terms[k]) for k, v in self.terms.items()))


def _same_value(a: float, b: float) -> bool:
    """``a == b``, with NaN equal to NaN."""
    return a == b or (a != a and b != b)


class RollController(Protocol):
    """The run-time step of any registered controller kind, at a fixed period.

    Attributes
    ----------
    dt_s : float
        Loop period [s].
    u_limit_rad : float
        Aileron limit [rad]; every ``u_rad`` is within +-this.
    params : dict of str to float
        The parameters in effect (recorded).
    terms : tuple of str
        The names of ``ControlStep.terms`` besides ``saturated`` and ``held``.
    lead_s : float
        How far ahead of now the controller reads the reference [s] (0: no preview).
    """

    dt_s: float
    u_limit_rad: float
    params: dict[str, float]
    terms: tuple[str, ...]
    lead_s: float

    def reset(self, u0_rad: float = 0.0, y0_rad: float | None = None) -> None:
        """Bumpless reset: hold ``u0_rad`` (clipped) at zero error; ``y0_rad`` the roll, if known."""
        ...

    @property
    def state(self) -> NDArray[np.float64]:
        """A copy of the controller state."""
        ...

    def step(self, r_rad: float, y_rad: float, r_ahead_rad: float | None = None) -> ControlStep:
        """Advance one period: the reference now, the measured roll, the reference ``lead_s`` ahead."""
        ...

    def describe(self) -> dict[str, Any]:
        """JSON-able description of what was built (recorded)."""
        ...
