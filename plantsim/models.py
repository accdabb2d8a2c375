"""The plant's linear models from the thesis, as state-space matrices in the thesis's own units.

Two models, chosen by :class:`ModelKind`:

``thesis-roll``
    The roll loop used throughout the thesis, eq. 4.3.9 with Appendix A's constant term:
    ``G(s) = (1.202 s^3 - 0.3684 s^2 - 5.064 s + 1.2685) / (s^4 + 1.551 s^3 + 4.848 s^2 + 3.25 s + 0.199)``,
    input aileron [deg], output roll angle [deg]. Realised in controllable canonical form. Numerically
    this is the p/rudder transfer function of the lateral model (docs/design.md section 3), used by the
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
import re
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.errors import ConfigError
from protocol.modelfile import (
    BUILTIN_MODEL_NAMES,
    ModelFile,
    StateSpaceModel,
    TransferFunctionModel,
    is_model_path,
    parse_model_text,
)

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
    "JsbsimAircraft",
    "PlantModel",
    "plant_model",
    "model_label",
    "lti_model_from_file",
    "load_model_file",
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
    name
        Its label (the built-in name, or a model file's ``name``).
    aileron_actuator
        ``(lag_s, rate_deg_s, limit_deg)`` of the aileron from a model file; None for the built-in
        Table 2.1.2 actuator.
    """

    kind: ModelKind | None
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
    name: str = ""
    aileron_actuator: tuple[float, float, float] | None = None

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
        name=ModelKind.THESIS_ROLL.value,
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
        name=ModelKind.F16_LATERAL.value,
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


# -- model files and other plants ------------------------------------------------------------------
_JSBSIM_PREFIX = "jsbsim:"
JSBSIM_AIRCRAFT = ("c172p", "f16")
"""The aircraft the project was built around; any other of JSBSim's library flies too (--list-aircraft)."""


@dataclass(frozen=True)
class JsbsimAircraft:
    """A nonlinear JSBSim aircraft flown by :mod:`plantsim.jsbsim_plant` (``--model jsbsim:NAME[@KCAS,FT]``).

    ``condition`` is None for the surveyed condition (:mod:`plantsim.jsbsim_aircraft`); whether
    JSBSim has the aircraft is checked when the plant loads it (the jsbsim package is optional).
    """

    aircraft: str
    condition: Any = None  # a plantsim.jsbsim_aircraft.Condition, or None

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", self.aircraft):
            raise ConfigError("--model", f"jsbsim:{self.aircraft}: not an aircraft name "
                              "(see plantsim --list-aircraft)")

    @classmethod
    def parse(cls, text: str) -> JsbsimAircraft:
        from plantsim.jsbsim_aircraft import parse_jsbsim_name

        name, cond = parse_jsbsim_name(text)
        return cls(name, cond)

    @property
    def label(self) -> str:
        if self.condition is None:
            return _JSBSIM_PREFIX + self.aircraft
        return f"{_JSBSIM_PREFIX}{self.aircraft}@{self.condition.speed_kcas:g},{self.condition.height_ft:g}"


PlantModel = ModelKind | ModelFile | JsbsimAircraft
"""What the plant can fly: a built-in linear model, a model file, or a JSBSim aircraft."""


def load_model_file(path: str) -> ModelFile:
    """Read and validate the model file at ``path`` (ConfigError naming ``--model`` or the key)."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise ConfigError("--model", f"cannot read model file {path!r}: {exc.strerror}") from None
    return parse_model_text(text, source=path)


def plant_model(value: PlantModel | str) -> PlantModel:
    """``--model`` as a :data:`PlantModel`: a built-in name, a path to a ``.toml`` model file, or
    ``jsbsim:c172p`` / ``jsbsim:f16``. Raises ConfigError for anything else."""
    if isinstance(value, ModelKind | ModelFile | JsbsimAircraft):
        return value
    if not isinstance(value, str):
        raise ConfigError("--model", f"must be a model name or file, got {value!r}")
    if value.startswith(_JSBSIM_PREFIX):
        return JsbsimAircraft.parse(value[len(_JSBSIM_PREFIX) :])
    if is_model_path(value):
        return load_model_file(value)
    try:
        return ModelKind(value)
    except ValueError:
        known = ", ".join([*BUILTIN_MODEL_NAMES, *(_JSBSIM_PREFIX + a for a in JSBSIM_AIRCRAFT)])
        raise ConfigError(
            "--model", f"unknown model {value!r}; known: {known}, or a PATH.toml model file"
        ) from None


def model_label(model: PlantModel) -> str:
    """A short label: the built-in name, ``file:NAME`` or ``jsbsim:NAME``."""
    if isinstance(model, ModelKind):
        return model.value
    if isinstance(model, ModelFile):
        return f"{model.name} ({model.source or 'model file'})"
    return model.label


def _tf_realisation(
    num: tuple[float, ...], den: tuple[float, ...]
) -> tuple[NDArray[np.float64], ...]:
    d = np.array(den, dtype=float)
    b = np.array(num, dtype=float) / d[0]
    d = d / d[0]
    n = len(d) - 1
    b = np.concatenate((np.zeros(n + 1 - len(b)), b))
    # controllable canonical form of a proper transfer function: D = b0, C = b[1:] - b0 a[1:]
    A = np.zeros((n, n))
    A[0, :] = -d[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = (b[1:] - b[0] * d[1:]).reshape(1, n)
    D = np.array([[b[0]]])
    return A, B, C, D


def _default_roll_loop(mf: ModelFile) -> RollLoopGains:
    # FBWA flies the thesis's PI gains with the sign of the model's low-frequency gain: a guess for
    # an unknown airframe (FBWA is the plant's convenience mode; the companion flies MANUAL).
    num, den = mf.roll_tf()
    n0 = next(c for c in reversed(num) if c != 0.0)
    d0 = next(c for c in reversed(den) if c != 0.0)
    sign = 1.0 if n0 / d0 > 0 else -1.0
    return RollLoopGains(kp=0.223 * sign, ki=0.0143 * sign)


def lti_model_from_file(mf: ModelFile) -> LtiModel:
    """The :class:`LtiModel` a model file describes (inputs aileron and, if the file names one,
    rudder, in [deg]; the other inputs of a state space are held at 0).

    ATTITUDE takes the roll from the file's roll output; the roll rate from its ``roll_rate`` output
    when named, else the derivative of the roll output (``C A x + C B u``; a direct feed-through
    ``D`` contributes no rate, since the surface's own rate is not part of the state); yaw and yaw
    rate from the named outputs, else 0.
    """
    act = (mf.actuator.lag_s, mf.actuator.rate_deg_s, mf.actuator.limit_deg)
    m = mf.model
    if isinstance(m, TransferFunctionModel):
        A, B, C, D = _tf_realisation(m.num, m.den)
        n = A.shape[0]
        att_x = np.zeros((4, n))
        att_u = np.zeros((4, 1))
        att_x[0] = C[0] * _RAD
        att_u[0, 0] = D[0, 0]  # deg/deg = rad/rad
        att_x[1] = (C @ A)[0] * _RAD
        att_u[1, 0] = (C @ B)[0, 0]
        return LtiModel(
            kind=None, A=_readonly(A), B=_readonly(B), C=_readonly(C), D=_readonly(D),
            state_names=tuple(f"x{i + 1}" for i in range(n)), input_names=("aileron_deg",),
            output_names=("roll_deg",), attitude_x=_readonly(att_x), attitude_u=_readonly(att_u),
            roll_output=0, roll_output_deg_per_unit=1.0, roll_loop=_default_roll_loop(mf),
            name=mf.name, aileron_actuator=act,
        )  # fmt: skip
    assert isinstance(m, StateSpaceModel)
    A = np.array(m.A, dtype=float)
    Bf = np.array(m.B, dtype=float)
    Cf = np.array(m.C, dtype=float)
    Df = np.array(m.D, dtype=float)
    cols = [m.aileron_index]
    if "rudder" in m.inputs and m.inputs.index("rudder") != m.aileron_index:
        cols.append(m.inputs.index("rudder"))
    # inputs per degree of surface
    per_deg = np.array([1.0 if m.input_units[j] == "deg" else _RAD for j in cols])
    B = Bf[:, cols] * per_deg
    D = Df[:, cols] * per_deg
    n = A.shape[0]
    to_si = np.array([_RAD if u.startswith("deg") else 1.0 for u in m.output_units])
    att_x = np.zeros((4, n))
    att_u = np.zeros((4, len(cols)))

    def put(row: int, name: str | None) -> None:
        j = m.output_index(name)
        if j is not None:
            att_x[row] = Cf[j] * to_si[j]
            att_u[row] = D[j] * to_si[j] * _DEG

    jr = m.roll_index
    put(0, m.roll)
    if m.roll_rate is not None:
        put(1, m.roll_rate)
    else:
        att_x[1] = (Cf[jr] @ A) * to_si[jr]
        att_u[1] = (Cf[jr] @ B) * to_si[jr] * _DEG
    put(2, m.yaw)
    put(3, m.yaw_rate)
    return LtiModel(
        kind=None, A=_readonly(A), B=_readonly(B), C=_readonly(Cf), D=_readonly(D),
        state_names=m.states, input_names=tuple(f"{m.inputs[j]}_deg" for j in cols),
        output_names=m.outputs, attitude_x=_readonly(att_x), attitude_u=_readonly(att_u),
        roll_output=jr, roll_output_deg_per_unit=1.0 if m.output_units[jr] == "deg" else _DEG,
        roll_loop=_default_roll_loop(mf), name=mf.name, aileron_actuator=act,
    )  # fmt: skip
