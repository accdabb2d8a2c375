"""Run-time roll controllers: spec, build once at the loop period, step at run time.

Every controller is one continuous SIMO state space on the TRUE error ``e = r - y``
[rad] with outputs the aileron ``u`` [rad] and the augmentation ``w`` [rad] (0 for
``pi``), built in closed form from the design math in :mod:`companion.design`,
discretised once (Tustin) and stepped as ``x+ = M [x; e; sat(u)]`` into preallocated
buffers. No I/O, no clock: the caller supplies ``r`` and ``y`` once per period.

The two-degree-of-freedom kind (``pi-ffc-2dof``) needs ``r`` and ``y`` separately (its
pre-filter acts on the reference only): it is one state space with two inputs ``[r, y]``,
stepped as ``x+ = M [x; r; y; sat(u)]``, with the same anti-windup and limits.

Non-finite input: the caller treats NaN as a missing sample, but ``step`` guards anyway.
If ``r`` or ``y`` is not finite, or the update would make the state non-finite, the state
is left unchanged and the previous aileron command is returned (``terms["held"] = 1``).
"""

from __future__ import annotations

import enum
import math
import platform
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import scipy
from numpy.typing import NDArray

from protocol.errors import ConfigError

from .design.closed_forms import ffc_closed_form, ffc_split_polys, pi_ffc_polys, two_dof_polys
from .design.models import AILERON_LIMIT_DEG, Model, roll_model
from .design.params import (
    F16_PI,
    FRONTIER_THESIS_ROLL,
    PI_FFC_F16,
    PI_FFC_THESIS_ROLL,
    THESIS_FFC,
    THESIS_PI,
    TwoDOFParams,
)
from .design.realise import (
    DiscretisationMethod,
    Realisation,
    TwoInputRealisation,
    realise,
    realise_two_dof,
    zoh_plant,
)

__all__ = [
    "ControllerKind",
    "ControllerSpec",
    "ControlStep",
    "DiscreteController",
    "default_params",
    "build_controller",
    "closed_form",
    "simulate_discrete_loop",
    "zoh_plant",
]


class ControllerKind(str, enum.Enum):
    """The controllers the companion can fly."""

    PI = "pi"
    """PI on the true error (thesis section 3.2)."""
    PI_FFC_THESIS = "pi-ffc-thesis"
    """The thesis's FFC exactly (section 4.4): tracks its own augmented output, not the roll."""
    PI_FFC = "pi-ffc"
    """PI plus a zero-DC-gain parallel compensator: the true roll keeps integral action."""
    PI_FFC_2DOF = "pi-ffc-2dof"
    """``pi-ffc`` with a reference pre-filter, ``u = K (F r - y)``: the design on the
    settling-undershoot front that beats the thesis PI on both (``companion.design.frontier``)."""


_PARAM_KEYS: dict[ControllerKind, tuple[str, ...]] = {
    ControllerKind.PI: ("kp", "ki"),
    ControllerKind.PI_FFC_THESIS: ("kp", "ki", "a1", "a2", "b1", "b2", "L"),
    ControllerKind.PI_FFC: ("kp", "ki", "beta"),
    ControllerKind.PI_FFC_2DOF: ("kp", "ki", "beta", "tz", "tp", "zeta"),
}
_POSITIVE = ("a1", "a2", "b1", "b2", "L", "zeta")
_NON_NEGATIVE = ("tz", "tp")


def _kind(kind: ControllerKind | str) -> ControllerKind:
    try:
        return ControllerKind(kind)
    except ValueError:
        known = ", ".join(k.value for k in ControllerKind)
        raise ConfigError("controller", f"unknown controller {kind!r}; known: {known}") from None


def _model(model: str) -> Model:
    try:
        return Model(model)
    except ValueError:
        known = ", ".join(m.value for m in Model)
        raise ConfigError("model", f"unknown model {model!r}; known: {known}") from None


def default_params(kind: ControllerKind | str, model: str = "thesis-roll") -> dict[str, float]:
    """Default parameters of a controller designed for a model.

    Parameters
    ----------
    kind : ControllerKind or str
    model : str
        ``"thesis-roll"`` or ``"f16-lateral"``.

    Returns
    -------
    dict of str to float
        ``pi``: kp [rad/rad], ki [1/s] (thesis-roll: 0.223, 0.0143; f16-lateral: tuned from
        that model, negative like its roll gain). ``pi-ffc-thesis``: kp, ki, a1, a2, b1, b2
        [rad/s], L [-] (0.223 0.0143 5 1 6 10 100 on thesis-roll). ``pi-ffc``: kp, ki,
        beta [-] (see ``companion.design.compensators``). ``pi-ffc-2dof``: kp, ki, beta and
        the pre-filter's tz [s], tp [s], zeta [-] (thesis-roll: the frontier design,
        ``companion.design.frontier.FRONTIER_THESIS_ROLL``; f16-lateral, whose roll loop is
        minimum phase: its pi-ffc with no pre-filter, tz = tp = 0).
    """
    k = _kind(kind)
    m = _model(model)
    g = THESIS_PI if m is Model.THESIS_ROLL else F16_PI
    if k is ControllerKind.PI:
        return {"kp": g.kp, "ki": g.ki}
    if k is ControllerKind.PI_FFC_THESIS:
        return {"kp": g.kp, "ki": g.ki, **THESIS_FFC}
    p = PI_FFC_THESIS_ROLL if m is Model.THESIS_ROLL else PI_FFC_F16
    if k is ControllerKind.PI_FFC_2DOF:
        if m is Model.THESIS_ROLL:
            return FRONTIER_THESIS_ROLL.as_dict()
        return {"kp": p.kp, "ki": p.ki, "beta": p.beta, "tz": 0.0, "tp": 0.0, "zeta": 1.0}
    return {"kp": p.kp, "ki": p.ki, "beta": p.beta}


@dataclass(frozen=True)
class ControllerSpec:
    """What to build: a controller kind, the model it is designed on, parameter overrides.

    Attributes
    ----------
    kind : ControllerKind
    model : str
        ``"thesis-roll"`` (default) or ``"f16-lateral"``.
    params : mapping of str to float
        Overrides of :func:`default_params`; an unknown key, a non-finite value, a
        non-positive a1, a2, b1, b2, L, zeta, or a negative tz, tp raises ``ConfigError``
        naming the key (so does a pre-filter with tp = 0 < tz, which is improper).
    """

    kind: ControllerKind
    model: str = "thesis-roll"
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        kind = _kind(self.kind)
        model = _model(self.model)
        allowed = _PARAM_KEYS[kind]
        clean: dict[str, float] = {}
        for key, value in dict(self.params).items():
            if key not in allowed:
                raise ConfigError(key, f"unknown parameter for {kind.value}; allowed: {', '.join(allowed)}")
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ConfigError(key, f"must be a number, got {value!r}") from None
            if not math.isfinite(v):
                raise ConfigError(key, f"must be finite, got {v}")
            if key in _POSITIVE and not v > 0.0:
                raise ConfigError(key, f"must be > 0, got {v}")
            if key in _NON_NEGATIVE and not v >= 0.0:
                raise ConfigError(key, f"must be >= 0, got {v}")
            if key == "beta" and not 0.0 <= v <= 1.0:
                raise ConfigError(key, f"must be in [0, 1], got {v}")
            clean[key] = v
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "model", model.value)
        object.__setattr__(self, "params", MappingProxyType(clean))
        if kind is ControllerKind.PI_FFC_2DOF:
            p = self.effective_params()
            if p["tp"] == 0.0 and p["tz"] != 0.0:
                raise ConfigError("tz", f"must be 0 when tp = 0 (the pre-filter would be improper), got {p['tz']}")

    def effective_params(self) -> dict[str, float]:
        """Defaults for (kind, model) updated with the overrides."""
        out = default_params(self.kind, self.model)
        out.update(self.params)
        return out


@dataclass(frozen=True)
class ControlStep:
    """One controller step.

    Attributes
    ----------
    u_rad : float
        Aileron command, saturated to +-u_limit_rad, always finite [rad].
    u_unsat_rad : float
        The linear controller's output before the limit [rad].
    error_rad : float
        True error ``r - y`` [rad] (NaN when the input was not finite).
    augmented_rad : float
        ``y + w`` for the FFC kinds [rad]; NaN for ``pi`` or a non-finite input.
    terms : dict of str to float
        What the controller did: ``pi``: p, i; ``pi-ffc-thesis``: v (the PI's output),
        w; ``pi-ffc``: e_aug (the PI's input, e - w), p, i, w; ``pi-ffc-2dof``: the same
        and r_f (the pre-filtered reference; e_aug = r_f - y - w); always ``saturated``
        and ``held`` (0 or 1).
    """

    u_rad: float
    u_unsat_rad: float
    error_rad: float
    augmented_rad: float
    terms: dict[str, float]


def closed_form(spec: ControllerSpec) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """The continuous controller of a spec, on the true error, as polynomials.

    Parameters
    ----------
    spec : ControllerSpec

    Returns
    -------
    outputs : dict of str to ndarray
        Numerators (highest power first) over the common denominator: ``"u"`` (aileron),
        ``"w"`` (augmentation), then the term signals (``"p"``; ``"v"``; ``"e_aug"``).
        ``pi-ffc-2dof`` adds ``"u_r"`` and ``"w_r"``: its aileron is ``u = K e + K_r r`` with
        ``K_r = u_r / den = K (F - 1)``, the pre-filter's feed-forward path (``w`` likewise).
    den : ndarray
        The common denominator. ``ct.tf(outputs["u"], den)`` is the K whose loop K G is
        the one that flies (margins; the true-roll response too, except for
        ``pi-ffc-2dof``, whose reference response is ``(K + K_r) G / (1 + K G)``).
    """
    return _closed_form(spec.kind, spec.model, spec.effective_params())


def _closed_form(kind: ControllerKind, model: str, p: Mapping[str, float]) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    if kind is ControllerKind.PI:
        nc = np.array([p["kp"], p["ki"]])
        den = np.array([1.0, 0.0])
        return {"u": nc, "w": np.zeros(1), "p": p["kp"] * den}, den
    plant = roll_model(model)
    if kind is ControllerKind.PI_FFC_THESIS:
        split = ffc_split_polys(plant.num, plant.den, (p["a1"], p["a2"]), (p["b1"], p["b2"]))
        cf = ffc_closed_form([p["kp"], p["ki"]], [1.0, 0.0], split, p["L"])
        return {"u": cf["u"], "w": cf["w"], "v": cf["v"]}, cf["den"]
    if kind is ControllerKind.PI_FFC_2DOF:
        tf2 = two_dof_polys(_two_dof_params(p), plant.num, plant.den)
        return {"u": tf2["u"], "w": tf2["w"], "e_aug": tf2["e_aug"], "u_r": tf2["u_r"], "w_r": tf2["w_r"]}, tf2["den"]
    cf = pi_ffc_polys(p["kp"], p["ki"], plant.num, plant.den, p["beta"])
    return {"u": cf["u"], "w": cf["w"], "e_aug": cf["e_aug"]}, cf["den"]


def _two_dof_params(p: Mapping[str, float]) -> TwoDOFParams:
    return TwoDOFParams(kp=p["kp"], ki=p["ki"], beta=p["beta"], tz=p["tz"], tp=p["tp"], zeta=p["zeta"])


class DiscreteController:
    """A controller realised at a fixed period; build it with :func:`build_controller`.

    Attributes
    ----------
    spec : ControllerSpec
    dt_s : float
        Loop period [s].
    u_limit_rad : float
        Aileron limit [rad]; the output is clipped to +-u_limit_rad and the state follows
        the clipped value (observer-form anti-windup, see
        ``companion.design.realise.antiwindup_gain``).
    params : dict of str to float
        The parameters actually used (defaults plus overrides).
    realisation : Realisation
        One input (the true error) or, for ``pi-ffc-2dof``, a
        :class:`~companion.design.twodof.TwoInputRealisation` with inputs ``[r, y]``.
    """

    def __init__(self, spec: ControllerSpec, realisation: Realisation, u_limit_rad: float,
                 params: Mapping[str, float]) -> None:
        self.spec = spec
        self.dt_s = realisation.dt_s
        self.u_limit_rad = float(u_limit_rad)
        self.params = dict(params)
        self.realisation = realisation
        r = realisation
        n = r.a.shape[0]
        self._n = n
        self._n_in = int(r.b.shape[1])
        self._x_ref = r.x_ref if isinstance(r, TwoInputRealisation) else None
        c_u = r.c[[0], :]
        d_u = r.d[[0], :]
        # x+ = [A - H C_u, B - H D_u, H] [x; e; sat(u)] (or [x; r; y; sat(u)]), one product per step.
        self._m = np.ascontiguousarray(np.hstack([r.a - r.h @ c_u, r.b - r.h @ d_u, r.h]))
        self._cd = np.ascontiguousarray(np.hstack([r.c, r.d]))
        self._z = np.zeros(n + self._n_in + 1)
        self._xnew = np.zeros(n)
        self._out = np.zeros(r.c.shape[0])
        self._names = r.outputs
        self._has_w = spec.kind is not ControllerKind.PI
        self._kp = float(self.params["kp"])
        self._last_u = 0.0
        self._ref_pending = False
        self.reset(0.0)

    def reset(self, u0_rad: float = 0.0, y0_rad: float | None = None) -> None:
        """Bumpless reset: set the state so that the output is ``u0_rad`` at zero error.

        ``u0_rad`` (e.g. the surface position when the companion engages) is clipped to
        the limits; a non-finite value counts as 0. For controllers with an integrator
        (``pi``, ``pi-ffc``, ``pi-ffc-2dof``) this is a steady state that holds ``u0`` for
        ever; the thesis's FFC has none, so its output starts at ``u0`` and relaxes.

        ``pi-ffc-2dof`` also starts its pre-filter settled on a reference equal to the roll
        ``y0_rad``, so that the filtered reference leaves from where the aircraft is; by
        default (None) on the roll measured at the next step. Other kinds ignore it.
        """
        u0 = float(u0_rad)
        if not math.isfinite(u0):
            u0 = 0.0
        u0 = min(max(u0, -self.u_limit_rad), self.u_limit_rad)
        n = self._n
        self._z[:n] = self.realisation.x1 * u0
        self._z[n:] = 0.0
        self._last_u = u0
        self._ref_pending = False
        if self._x_ref is not None:
            y0 = None if y0_rad is None else float(y0_rad)
            if y0 is not None and math.isfinite(y0):
                self._z[:n] += self._x_ref * y0
            else:
                self._ref_pending = True

    @property
    def state(self) -> NDArray[np.float64]:
        """A copy of the controller state."""
        return self._z[: self._n].copy()

    def step(self, r_rad: float, y_rad: float) -> ControlStep:
        """Advance one period.

        Parameters
        ----------
        r_rad : float
            Reference roll angle [rad].
        y_rad : float
            Measured (true) roll angle [rad].

        Returns
        -------
        ControlStep
            The aileron command to apply for this period and the controller's signals.
        """
        n = self._n
        e = r_rad - y_rad
        if not math.isfinite(e):
            return self._held()
        z = self._z
        if self._n_in == 1:
            z[n] = e
        else:
            if self._ref_pending:
                x0 = z[:n] + self._x_ref * y_rad
                if not np.isfinite(x0).all():
                    return self._held()
                z[:n] = x0
                self._ref_pending = False
            z[n] = r_rad
            z[n + 1] = y_rad
        k = n + self._n_in
        np.dot(self._cd, z[:k], out=self._out)
        u_unsat = float(self._out[0])
        if not math.isfinite(u_unsat):
            return self._held()
        lim = self.u_limit_rad
        u = lim if u_unsat > lim else (-lim if u_unsat < -lim else u_unsat)
        z[k] = u
        np.dot(self._m, z, out=self._xnew)
        if not np.isfinite(self._xnew).all():
            return self._held()
        z[:n] = self._xnew
        self._last_u = u
        out = self._out
        terms = {name: float(out[i]) for i, name in enumerate(self._names) if i > 0}
        kind = self.spec.kind
        if kind is ControllerKind.PI:
            terms.pop("w")
            terms["i"] = u_unsat - terms["p"]
        elif kind in (ControllerKind.PI_FFC, ControllerKind.PI_FFC_2DOF):
            terms["p"] = self._kp * terms["e_aug"]
            terms["i"] = u_unsat - terms["p"]
        terms["saturated"] = 1.0 if u != u_unsat else 0.0
        terms["held"] = 0.0
        aug = y_rad + float(out[1]) if self._has_w else math.nan
        return ControlStep(u_rad=u, u_unsat_rad=u_unsat, error_rad=e, augmented_rad=aug, terms=terms)

    def _held(self) -> ControlStep:
        terms = {name: math.nan for name in self._names[1:]}
        if self.spec.kind is ControllerKind.PI:
            terms.pop("w")
            terms["i"] = math.nan
        elif self.spec.kind in (ControllerKind.PI_FFC, ControllerKind.PI_FFC_2DOF):
            terms["p"] = math.nan
            terms["i"] = math.nan
        terms["saturated"] = 0.0
        terms["held"] = 1.0
        return ControlStep(u_rad=self._last_u, u_unsat_rad=self._last_u, error_rad=math.nan,
                           augmented_rad=math.nan, terms=terms)

    def describe(self) -> dict[str, Any]:
        """JSON-able description: what was built, its discrete matrices, library versions."""
        r = self.realisation
        a_c, b_c, c_c, d_c = r.continuous_abcd
        two = isinstance(r, TwoInputRealisation)
        out: dict[str, Any] = {
            "kind": self.spec.kind.value,
            "model": self.spec.model,
            "params": dict(self.params),
            "dt_s": self.dt_s,
            "method": "tustin" if r.method is DiscretisationMethod.TUSTIN else "zoh",
            "u_limit_rad": self.u_limit_rad,
            "input": ("[r_rad, y_rad] (reference, measured roll; the pre-filter acts on r)" if two
                      else "e_rad = r_rad - y_rad (true error)"),
            "outputs": ["u_rad", "w_rad"],
            "A": r.a.tolist(),
            "B": r.b.tolist(),
            "C": r.c[:2].tolist(),
            "D": r.d[:2].tolist(),
            "H_antiwindup": r.h.tolist(),
            "x_reset_per_rad": r.x1.tolist(),
            "terms": {name: {"C": r.c[i].tolist(), "D": r.d[i].tolist()}
                      for i, name in enumerate(r.outputs) if i >= 2},
            "continuous": {"A": a_c.tolist(), "B": b_c.tolist(), "C": c_c[:2].tolist(), "D": d_c[:2].tolist()},
            "versions": {
                "python": platform.python_version(),
                "numpy": np.__version__,
                "scipy": scipy.__version__,
            },
        }
        if two:
            out["x_reference_per_rad"] = r.x_ref.tolist()
        return out


def build_controller(spec: ControllerSpec, dt_s: float, *, u_limit_rad: float = math.radians(AILERON_LIMIT_DEG)) -> DiscreteController:
    """Build a controller for a loop period.

    Parameters
    ----------
    spec : ControllerSpec
    dt_s : float
        Loop period [s] (e.g. 0.02 at 50 Hz).
    u_limit_rad : float
        Aileron limit [rad] (Table 2.1.2: 21.5 deg).

    Returns
    -------
    DiscreteController
        Reset to zero output.

    Raises
    ------
    ConfigError
        For a non-positive or non-finite ``dt_s`` or ``u_limit_rad``.
    """
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise ConfigError("dt_s", f"must be a positive finite period, got {dt_s!r}")
    if not (math.isfinite(u_limit_rad) and u_limit_rad > 0.0):
        raise ConfigError("u_limit_rad", f"must be positive and finite, got {u_limit_rad!r}")
    params = spec.effective_params()
    real: Realisation
    if spec.kind is ControllerKind.PI_FFC_2DOF:
        plant = roll_model(spec.model)
        tf2 = two_dof_polys(_two_dof_params(params), plant.num, plant.den)
        k_outputs = {"u": tf2["k_u"], "w": tf2["k_w"], "e_aug": tf2["k_e_aug"]}
        real = realise_two_dof(k_outputs, tf2["k_den"], tf2["f_num"], tf2["f_den"], float(dt_s))
    else:
        outputs, den = _closed_form(spec.kind, spec.model, params)
        real = realise(outputs, den, float(dt_s), DiscretisationMethod.TUSTIN)
    return DiscreteController(spec, real, u_limit_rad, params)


def simulate_discrete_loop(
    controller: DiscreteController,
    plant_d: tuple[NDArray[np.float64], ...],
    r_rad: NDArray[np.float64],
    *,
    output_noise_rad: NDArray[np.float64] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Simulate the sampled loop: controller against a discrete (ZOH) plant.

    At tick k the plant's output ``y_k`` is measured, the controller computes ``u_k``
    and the plant holds it for one period. The controller is used as it is (reset it
    first for a run from rest); the plant starts at rest.

    Parameters
    ----------
    controller : DiscreteController
    plant_d : tuple of ndarray
        ``(A, B, C, D)`` of a strictly proper SISO plant at the controller's period
        (see :func:`zoh_plant`), aileron [rad] -> roll [rad].
    r_rad : ndarray
        Reference per tick [rad].
    output_noise_rad : ndarray, optional
        Added to the measured roll per tick [rad].

    Returns
    -------
    dict of str to ndarray
        ``y`` (true roll), ``u``, ``u_unsat``, ``e``, ``aug`` per tick [rad].
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in plant_d)
    if np.any(d != 0.0):
        raise ValueError("the plant must be strictly proper (no direct feed-through)")
    r = np.asarray(r_rad, dtype=float)
    noise = np.zeros_like(r) if output_noise_rad is None else np.asarray(output_noise_rad, dtype=float)
    x = np.zeros(a.shape[0])
    out = {k: np.empty(r.size) for k in ("y", "u", "u_unsat", "e", "aug")}
    for k in range(r.size):
        y = float(c[0] @ x)
        s = controller.step(float(r[k]), y + float(noise[k]))
        out["y"][k] = y
        out["u"][k] = s.u_rad
        out["u_unsat"][k] = s.u_unsat_rad
        out["e"][k] = s.error_rad
        out["aug"][k] = s.augmented_rad
        x = a @ x + b[:, 0] * s.u_rad
    return out
