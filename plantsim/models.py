"""The plant's linear models from the thesis, as state-space matrices in the thesis's own units.

Two models, chosen by :class:`ModelKind`:

``thesis-roll``
    The roll loop used throughout the thesis, eq. 4.3.9 with Appendix A's constant term:
    ``G(s) = (1.202 s^3 - 0.3684 s^2 - 5.064 s + 1.2685) / (s^4 + 1.551 s^3 + 4.848 s^2 + 3.25 s + 0.199)``,
    input aileron [deg], output roll angle [deg]. Realised in controllable canonical form. Numerically
    this is the p/rudder transfer function of the lateral model (DESIGN.md section 3), used by the
    thesis as roll/aileron; the plant keeps the thesis's label.
``f16-lateral``
    The lateral-directional state space of eq. 2.3.1-2.3.4: states (beta [rad], phi [rad], psi [rad],
    p [rad/s], r [rad/s]), inputs (aileron [deg], rudder [deg]), outputs the states with p and r in
    [deg/s]. The printed A matrix drops an entry in row 3; it is ``psi_dot = 1.0561 r``.

Each model also says how its state maps to what ATTITUDE reports (SI: rad, rad/s), as linear maps of
the state and of the current surface deflections, and carries the gains of the simple roll loop the
plant's FBWA mode flies with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ModelKind",
    "LtiModel",
    "RollLoopGains",
    "ATTITUDE_OUTPUTS",
    "THESIS_ROLL_NUM",
    "THESIS_ROLL_DEN",
    "F16_LATERAL_A",
    "F16_LATERAL_B",
    "TRIM_PITCH_RAD",
    "lti_model",
]

_DEG = 180.0 / math.pi  # deg per rad
_RAD = math.pi / 180.0  # rad per deg

#: What :attr:`LtiModel.attitude_x` / :attr:`LtiModel.attitude_u` rows produce, in this order (SI).
ATTITUDE_OUTPUTS = ("roll_rad", "rollspeed_rad_s", "yaw_rad", "yawspeed_rad_s")

#: eq. 4.3.9 numerator, constant term from Appendix A (the equation prints 1.268).
THESIS_ROLL_NUM = (1.202, -0.3684, -5.064, 1.2685)
#: eq. 4.3.9 denominator.
THESIS_ROLL_DEN = (1.0, 1.551, 4.848, 3.25, 0.199)

#: eq. 2.3.1, row 3 completed as psi_dot = 1.0561 r.
F16_LATERAL_A = (
    (-0.13150, 0.1458, 0.0, 0.32434, -0.93964),
    (0.0, 0.0, 0.0, 1.0, 0.33976),
    (0.0, 0.0, 0.0, 0.0, 1.0561),
    (-10.614, 0.0, 0.0, -1.1793, 1.0023),
    (0.99655, 0.0, 0.0, -0.0018174, -0.25855),
)
#: eq. 2.3.2, columns (aileron, rudder) [per deg].
F16_LATERAL_B = (
    (0.00012049, 0.00032897),
    (0.0, 0.0),
    (0.0, 0.0),
    (-0.1031578, 0.020987),
    (-0.0021330, -0.010715),
)


#: The airframe's trim pitch [rad] that the lateral model was linearised at: its kinematic rows are
#: phi_dot = p + tan(theta_e) r (A[1][4] = 0.33976) and psi_dot = r / cos(theta_e) (A[2][4] = 1.0561),
#: both giving theta_e = 18.8 deg. ATTITUDE reports it as the (held) pitch.
TRIM_PITCH_RAD = math.atan(F16_LATERAL_A[1][4])


class ModelKind(str, Enum):
    """Which linear model the plant flies (``--model``)."""

    THESIS_ROLL = "thesis-roll"
    F16_LATERAL = "f16-lateral"


@dataclass(frozen=True)
class RollLoopGains:
    """Gains of the FBWA roll loop, in degrees: ``aileron = kp e + ki integral(e) - kd p``.

    ``e`` is the bank error [deg], ``p`` the roll rate [deg/s], the output aileron [deg].
    """

    kp: float
    ki: float
    kd: float = 0.0


@dataclass(frozen=True, eq=False)
class LtiModel:
    """A continuous LTI model ``x' = A x + B u, y = C x + D u`` in the thesis's units.

    Attributes
    ----------
    kind
        Which model this is.
    A, B, C, D
        State-space matrices (thesis units; inputs in [deg]).
    state_names, input_names, output_names
        Labels, with units.
    attitude_x, attitude_u
        ``(4, n)`` and ``(4, m)``: ATTITUDE quantities (:data:`ATTITUDE_OUTPUTS`, SI) as
        ``attitude_x @ x + attitude_u @ surfaces_rad``.
    roll_output
        Index into ``y`` of the roll angle output (for transfer functions).
    roll_output_deg_per_unit
        Degrees per unit of that output (1 for thesis-roll, 180/pi for f16-lateral's phi in rad).
    roll_loop
        FBWA roll loop gains for this model.
    """

    kind: ModelKind
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    attitude_x: NDArray[np.float64] = field(repr=False)
    attitude_u: NDArray[np.float64] = field(repr=False)
    roll_output: int
    roll_output_deg_per_unit: float
    roll_loop: RollLoopGains

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _thesis_roll() -> LtiModel:
    num = np.array(THESIS_ROLL_NUM, dtype=float)
    den = np.array(THESIS_ROLL_DEN, dtype=float)
    n = len(den) - 1
    # controllable canonical form: x1^(n) + a1 x1^(n-1) + ... = u, y = sum b_i x
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, n))
    C[0, n - len(num) :] = num
    D = np.zeros((1, 1))
    # roll [rad] = C x / DEG; rollspeed [rad/s] = (C A x + C B delta_deg) / DEG, delta_deg = DEG delta_rad
    att_x = np.zeros((4, n))
    att_x[0] = C[0] * _RAD
    att_x[1] = (C @ A)[0] * _RAD
    att_u = np.zeros((4, 1))
    att_u[1, 0] = (C @ B)[0, 0]  # * _RAD * _DEG
    return LtiModel(
        kind=ModelKind.THESIS_ROLL,
        A=_readonly(A),
        B=_readonly(B),
        C=_readonly(C),
        D=_readonly(D),
        state_names=tuple(f"x{i + 1}" for i in range(n)),
        input_names=("aileron_deg",),
        output_names=("roll_deg",),
        attitude_x=_readonly(att_x),
        attitude_u=_readonly(att_u),
        roll_output=0,
        roll_output_deg_per_unit=1.0,
        # the thesis's PI (pidtune): phase margin 60 deg, gain margin 2.33 on G
        roll_loop=RollLoopGains(kp=0.223, ki=0.0143),
    )


def _f16_lateral() -> LtiModel:
    A = np.array(F16_LATERAL_A, dtype=float)
    B = np.array(F16_LATERAL_B, dtype=float)
    C = np.diag([1.0, 1.0, 1.0, 57.29578, 57.29578])
    D = np.zeros((5, 2))
    att_x = np.zeros((4, 5))
    att_x[0, 1] = 1.0  # roll = phi [rad]
    att_x[1, 3] = 1.0  # rollspeed = p [rad/s]
    att_x[2, 2] = 1.0  # yaw = psi [rad]
    att_x[3, 4] = 1.0  # yawspeed = r [rad/s]
    return LtiModel(
        kind=ModelKind.F16_LATERAL,
        A=_readonly(A),
        B=_readonly(B),
        C=_readonly(C),
        D=_readonly(D),
        state_names=("beta_rad", "phi_rad", "psi_rad", "p_rad_s", "r_rad_s"),
        input_names=("aileron_deg", "rudder_deg"),
        output_names=("beta_rad", "phi_rad", "psi_rad", "p_deg_s", "r_deg_s"),
        attitude_x=_readonly(att_x),
        attitude_u=_readonly(np.zeros((4, 2))),
        roll_output=1,
        roll_output_deg_per_unit=_DEG,
        # positive aileron rolls this airframe left (DC gain of phi/aileron is -39.8 deg/deg), so
        # the gains are negative; chosen on the continuous loop with the Table 2.1.2 lag: 2 %
        # settling in 7.4 s, 0.2 % overshoot (tests fly it through the plant's FBWA mode)
        roll_loop=RollLoopGains(kp=-0.2, ki=-0.005, kd=-0.2),
    )


_BUILDERS = {ModelKind.THESIS_ROLL: _thesis_roll, ModelKind.F16_LATERAL: _f16_lateral}
_CACHE: dict[ModelKind, LtiModel] = {}


def lti_model(kind: ModelKind | str) -> LtiModel:
    """The :class:`LtiModel` for ``kind`` (a :class:`ModelKind` or its string value).

    Raises
    ------
    ValueError
        For an unknown model name.
    """
    kind = ModelKind(kind)
    if kind not in _CACHE:
        _CACHE[kind] = _BUILDERS[kind]()
    return _CACHE[kind]
