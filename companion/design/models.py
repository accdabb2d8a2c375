"""The aircraft models of the thesis: the roll loop G(s), the F-16 lateral state space, actuator, noise.

Sign and unit conventions: control-surface inputs in degrees, roll angle out in degrees. A
ratio deg/deg is the same as rad/rad, so every roll transfer function here can be used
unchanged on radians.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._poly import trim

__all__ = [
    "Model",
    "RollModel",
    "ROLL_MODELS",
    "roll_model",
    "THESIS_ROLL_NUM",
    "THESIS_ROLL_DEN",
    "F16_ROLL_NUM",
    "F16_ROLL_DEN",
    "F16_A",
    "F16_B",
    "F16_C",
    "F16_D",
    "F16_STATES",
    "F16_INPUTS",
    "RAD_TO_DEG",
    "AILERON_LIMIT_DEG",
    "AILERON_RATE_LIMIT_DEG_S",
    "AILERON_TIME_CONSTANT_S",
]

RAD_TO_DEG = 57.29578
"""The thesis's rad -> deg factor (eq. 2.3.3), kept to its printed digits."""


class Model(str, enum.Enum):
    """The plant models a controller can be designed for."""

    THESIS_ROLL = "thesis-roll"
    F16_LATERAL = "f16-lateral"


# Roll loop used throughout the thesis, eq. 4.3.9 and Appendix A (`num`, `den`):
# aileron [deg] -> roll angle [deg]. Numerically it is the p/rudder transfer function of
# eq. 2.3.7 with the constant 1.2685 (the script) in place of 0.2685 (the equation).
THESIS_ROLL_NUM: tuple[float, ...] = (1.202, -0.3684, -5.064, 1.2685)
THESIS_ROLL_DEN: tuple[float, ...] = (1.0, 1.551, 4.848, 3.25, 0.199)

# Lateral-directional state space, eq. 2.3.1-2.3.4. States beta [rad], phi [rad],
# psi [rad], p [rad/s], r [rad/s]; inputs aileron, rudder [deg]. The printed A has only
# four entries in its third row. Row 2 is phi_dot = p + tan(theta) r (tan(theta) = 0.33976,
# theta = 18.8 deg) and row 3 is psi_dot = r / cos(theta) = 1.0561 r: [0 0 0 0 1.0561].
F16_STATES: tuple[str, ...] = ("beta", "phi", "psi", "p", "r")
F16_INPUTS: tuple[str, ...] = ("aileron", "rudder")
F16_A: NDArray[np.float64] = np.array(
    [
        [-0.13150, 0.1458, 0.0, 0.32434, -0.93964],
        [0.0, 0.0, 0.0, 1.0, 0.33976],
        [0.0, 0.0, 0.0, 0.0, 1.0561],
        [-10.614, 0.0, 0.0, -1.1793, 1.0023],
        [0.99655, 0.0, 0.0, -0.0018174, -0.25855],
    ]
)
F16_B: NDArray[np.float64] = np.array(
    [
        [0.00012049, 0.00032897],
        [0.0, 0.0],
        [0.0, 0.0],
        [-0.1031578, 0.020987],
        [-0.0021330, -0.010715],
    ]
)
# eq. 2.3.3: outputs p and r converted to deg/s.
F16_C: NDArray[np.float64] = np.array(
    [
        [0.0, 0.0, 0.0, RAD_TO_DEG, 0.0],
        [0.0, 0.0, 0.0, 0.0, RAD_TO_DEG],
    ]
)
F16_D: NDArray[np.float64] = np.zeros((2, 2))

# Table 2.1.2, aileron row.
AILERON_LIMIT_DEG = 21.5
AILERON_RATE_LIMIT_DEG_S = 80.0
AILERON_TIME_CONSTANT_S = 0.0495

for _arr in (F16_A, F16_B, F16_C, F16_D):
    _arr.setflags(write=False)

# f16_roll_tf() (python-control's ss2tf of the state space above, psi removed), stored to full
# precision so that a flight needs no state-space conversion; the tests check it against the
# computation.
F16_ROLL_NUM: tuple[float, ...] = (-5.952029328799905, -2.549601458922352, -7.7777381275705055)
F16_ROLL_DEN: tuple[float, ...] = (1.0, 1.5693500000000002, 4.8747498720200015, 3.2270155417751334,
                                   0.19530742205808135)


@dataclass(frozen=True)
class RollModel:
    """A roll transfer function a controller is designed on, as plain polynomials.

    Attributes
    ----------
    name : str
        The model's key (``"thesis-roll"``, ``"f16-lateral"``, or a model file's name).
    num, den : tuple of float
        Aileron [deg] -> roll angle [deg] (the same ratio in [rad/rad]), highest power first.
    """

    name: str
    num: tuple[float, ...]
    den: tuple[float, ...]

    def __post_init__(self) -> None:
        num = tuple(float(c) for c in self.num)
        den = tuple(float(c) for c in self.den)
        if not (num and den and any(den) and all(np.isfinite(num + den))):
            raise ValueError(f"model {self.name!r}: numerator and denominator must be finite, den non-zero")
        if trim(num).size > trim(den).size:
            raise ValueError(f"model {self.name!r}: the roll transfer function must be proper")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)


ROLL_MODELS: dict[Model, RollModel] = {
    Model.THESIS_ROLL: RollModel(Model.THESIS_ROLL.value, THESIS_ROLL_NUM, THESIS_ROLL_DEN),
    Model.F16_LATERAL: RollModel(Model.F16_LATERAL.value, F16_ROLL_NUM, F16_ROLL_DEN),
}
"""The built-in models' roll transfer functions (no python-control needed)."""


def roll_model(model: str | Model | RollModel) -> RollModel:
    """The :class:`RollModel` for a built-in model's key (a ``RollModel`` is returned as is).

    Raises
    ------
    ValueError
        For an unknown model name (the message lists the known ones).
    """
    if isinstance(model, RollModel):
        return model
    try:
        m = Model(model)
    except ValueError:
        known = ", ".join(x.value for x in Model)
        raise ValueError(f"unknown model {model!r}; known: {known}") from None
    return ROLL_MODELS[m]
