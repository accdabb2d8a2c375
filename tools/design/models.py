"""The aircraft models as python-control objects: the roll loop G(s), the F-16 lateral state space, actuator, noise.

The models' numbers are the flight's (:mod:`companion.design.models`, plain polynomials and
matrices); here they become ``control.TransferFunction`` and ``control.StateSpace`` for the
design math, the report and the tests. Sign and unit conventions are those of the flight's
module: control-surface inputs in degrees, roll angle out in degrees.
"""

from __future__ import annotations

import control as ct
import numpy as np
from numpy.typing import NDArray

from companion.design._poly import trim
from companion.design.models import (
    AILERON_TIME_CONSTANT_S,
    F16_A,
    F16_B,
    F16_C,
    F16_D,
    F16_INPUTS,
    F16_STATES,
    RAD_TO_DEG,
    THESIS_ROLL_DEN,
    THESIS_ROLL_NUM,
    Model,
    RollModel,
    roll_model,
)

__all__ = [
    "model_tf",
    "thesis_roll_tf",
    "f16_lateral_ss",
    "f16_lateral_tfs",
    "f16_roll_tf",
    "roll_tf",
    "aileron_actuator_tf",
    "noise_tf",
]


def model_tf(model: RollModel) -> ct.TransferFunction:
    """A :class:`~companion.design.models.RollModel` as a python-control transfer function."""
    return ct.tf(list(model.num), list(model.den))


def thesis_roll_tf() -> ct.TransferFunction:
    """The thesis's roll loop G(s) (eq. 4.3.9, Appendix A).

    Returns
    -------
    control.TransferFunction
        Aileron [deg] -> roll angle [deg]; two right-half-plane zeros (2.0846, 0.2497).
    """
    return ct.tf(list(THESIS_ROLL_NUM), list(THESIS_ROLL_DEN))


def f16_lateral_ss() -> ct.StateSpace:
    """The F-16 lateral-directional state space of eq. 2.3.1-2.3.4.

    Returns
    -------
    control.StateSpace
        Inputs aileron, rudder [deg]; outputs p, r [deg/s]; states beta, phi, psi [rad],
        p, r [rad/s].
    """
    return ct.ss(
        F16_A,
        F16_B,
        F16_C,
        F16_D,
        inputs=list(F16_INPUTS),
        outputs=["p", "r"],
        states=list(F16_STATES),
    )


def _without_psi(c: NDArray[np.float64], b: NDArray[np.float64]) -> ct.StateSpace:
    # psi feeds no other state (its column of A is zero) and is not observed, so it is an
    # unobservable integrator: deleting it is the exact form of "the psi pole at 0 cancels",
    # with no numerical pole-zero cancellation.
    keep = [0, 1, 3, 4]
    return ct.ss(F16_A[np.ix_(keep, keep)], b[keep, :], c[:, keep], np.zeros((c.shape[0], b.shape[1])))


def _siso_tf(sys: ct.StateSpace) -> ct.TransferFunction:
    g = ct.ss2tf(sys)
    return ct.tf(trim(g.num[0][0]), trim(g.den[0][0]))


def f16_lateral_tfs() -> dict[str, ct.TransferFunction]:
    """The four transfer functions of eq. 2.3.5-2.3.8, computed from the state space.

    Returns
    -------
    dict of str to control.TransferFunction
        Keys ``"p/aileron"``, ``"r/aileron"``, ``"p/rudder"``, ``"r/rudder"``:
        rate [deg/s] per surface [deg], with the psi pole at 0 removed.
    """
    out: dict[str, ct.TransferFunction] = {}
    for i, y in enumerate(("p", "r")):
        for j, u in enumerate(F16_INPUTS):
            out[f"{y}/{u}"] = _siso_tf(_without_psi(F16_C[[i], :], F16_B[:, [j]]))
    return out


def f16_roll_tf() -> ct.TransferFunction:
    """Roll angle per aileron of the F-16 lateral model.

    Returns
    -------
    control.TransferFunction
        Aileron [deg] -> roll angle [deg] (``RAD_TO_DEG * phi[rad] / delta_a[deg]``);
        minimum phase, DC gain about -39.8 (negative: positive aileron rolls left).
    """
    c_phi = np.zeros((1, 5))
    c_phi[0, 1] = RAD_TO_DEG
    return _siso_tf(_without_psi(c_phi, F16_B[:, [0]]))


def roll_tf(model: str | Model) -> ct.TransferFunction:
    """The roll transfer function a controller is designed on.

    Parameters
    ----------
    model : str or Model
        ``"thesis-roll"`` or ``"f16-lateral"``.

    Returns
    -------
    control.TransferFunction
        Aileron [deg] -> roll angle [deg], the same ratio in [rad/rad].

    Raises
    ------
    ValueError
        For an unknown model name (the message lists the known ones).
    """
    return model_tf(roll_model(model))


def aileron_actuator_tf() -> ct.TransferFunction:
    """Linear part of the aileron actuator (Table 2.1.2): ``1 / (0.0495 s + 1)``.

    The +-21.5 deg limit and 80 deg/s rate limit are nonlinear; see the module constants.
    """
    return ct.tf([1.0], [AILERON_TIME_CONSTANT_S, 1.0])


def noise_tf() -> ct.TransferFunction:
    """The disturbance of section 4.6, ``N(s) = 0.5 / (s + 4)``, added to the loop output."""
    return ct.tf([0.5], [1.0, 4.0])

