"""Run-time roll controllers: spec, build once at the loop period, step at run time.

What a controller kind is (its parameters, defaults, checks, closed form and recorded terms)
is one entry of :mod:`companion.registry`. Here a :class:`ControllerSpec` picks a
kind, a model and parameter overrides (validated at once), :func:`build_controller` realises
the entry's closed form at the loop period (Tustin, once), and :class:`DiscreteController`
steps that realisation as ``x+ = M [x; e; sat(u)]`` (or ``M [x; r; y; sat(u)]`` when the kind
has a reference pre-filter) into preallocated buffers, reporting the terms the entry named.
The step knows nothing of kinds. No I/O, no clock: the caller supplies ``r`` and ``y`` once
per period. Numpy only: neither scipy nor python-control is imported.

Non-finite input: the caller treats NaN as a missing sample, but ``step`` guards anyway.
If ``r`` or ``y`` is not finite, or the update would make the state non-finite, the state
is left unchanged and the previous aileron command is returned (``terms["held"] = 1``).
"""

from __future__ import annotations

import math
import platform
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.errors import ConfigError

from .control_step import ControlStep, RollController
from .design._poly import trim
from .design.models import AILERON_LIMIT_DEG, Model, RollModel, roll_model
from .design.realise import DiscretisationMethod, Realisation, TwoInputRealisation
from .registry import (
    ControllerKind,
    controller_kind,
    entry,
    kind_name,
    parameters,
    realise_closed_form,
)

__all__ = [
    "RollController",
    "ControllerKind",
    "ControllerSpec",
    "ControlStep",
    "DiscreteController",
    "default_params",
    "build_controller",
    "closed_form",
    "simulate_discrete_loop",
]


def _model(model: str | Model | RollModel) -> RollModel:
    try:
        return roll_model(model)
    except ValueError as exc:
        raise ConfigError("model", str(exc)) from None


def default_params(kind: str, model: str | Model | RollModel = Model.THESIS_ROLL) -> dict[str, float]:
    """Default parameters of a controller designed for a model (the registry entry's defaults).

    Parameters
    ----------
    kind : str
        A registered kind (a :class:`ControllerKind` or a name).
    model : str, Model or RollModel
        ``"thesis-roll"`` (default), ``"f16-lateral"``, or a model's transfer function.

    Returns
    -------
    dict of str to float
        ``pi``: kp [rad/rad], ki [1/s] (thesis-roll: 0.223, 0.0143; f16-lateral: tuned from
        that model, negative like its roll gain). ``pi-ffc-thesis``: kp, ki, a1, a2, b1, b2
        [rad/s], L [-] (0.223 0.0143 5 1 6 10 100 on thesis-roll). ``pi-ffc``: kp, ki,
        beta [-] (see ``tools.design.compensators``). ``pi-ffc-2dof``: kp, ki, beta and
        the pre-filter's tz [s], tp [s], zeta [-] (thesis-roll: the frontier design,
        ``companion.design.params.FRONTIER_THESIS_ROLL``; f16-lateral, whose roll loop is
        minimum phase: its pi-ffc with no pre-filter, tz = tp = 0).
    """
    return parameters(kind, _model(model)).as_dict()


@dataclass(frozen=True)
class ControllerSpec:
    """What to build: a controller kind, the model it is designed on, parameter overrides.

    Validated when made (the registry entry's checks): an unknown kind, model or parameter
    name, a non-finite value or one the entry refuses raises ``ConfigError`` naming it.

    Attributes
    ----------
    kind : str
        A registered kind: a :class:`ControllerKind` for a built-in one, else its name (a
        built-in kind's name is accepted and converted).
    model : RollModel
        The model's transfer function; ``"thesis-roll"`` (default) or ``"f16-lateral"``
        (or a :class:`~companion.design.models.Model`) is accepted and converted.
    params : mapping of str to float
        Overrides of the entry's defaults (read-only).
    parameters : dataclass
        The typed parameters in effect (defaults updated with ``params``).
    """

    kind: str
    model: RollModel | Model | str = Model.THESIS_ROLL
    params: Mapping[str, float] = field(default_factory=dict)
    parameters: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        kind = controller_kind(self.kind)
        model = _model(self.model)
        overrides = dict(self.params)
        typed = parameters(kind, model, overrides)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "params", MappingProxyType({k: float(v) for k, v in overrides.items()}))
        object.__setattr__(self, "parameters", typed)

    @property
    def model_name(self) -> str:
        """The model's key, as recorded."""
        assert isinstance(self.model, RollModel)
        return self.model.name

    def effective_params(self) -> dict[str, float]:
        """Defaults for (kind, model) updated with the overrides, as plain floats."""
        return self.parameters.as_dict()


def closed_form(spec: ControllerSpec) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """The continuous controller of a spec, on the true error, as polynomials.

    Parameters
    ----------
    spec : ControllerSpec

    Returns
    -------
    outputs : dict of str to ndarray
        Numerators (highest power first) over the common denominator: ``"u"`` (aileron),
        ``"w"`` (augmentation, 0 where the kind has none), then the term signals. A kind
        with a reference pre-filter F adds ``"u_r"`` and ``"w_r"``: its aileron is
        ``u = K e + K_r r`` with ``K_r = u_r / den = K (F - 1)``, the pre-filter's
        feed-forward path (``w`` likewise).
    den : ndarray
        The common denominator. ``ct.tf(outputs["u"], den)`` is the K whose loop K G is
        the one that flies (margins; the true-roll response too, except with a pre-filter,
        whose reference response is ``(K + K_r) G / (1 + K G)``).
    """
    assert isinstance(spec.model, RollModel)  # ControllerSpec.__post_init__ resolved it
    cf = entry(spec.kind).closed_form(spec.parameters, spec.model)
    outputs = dict(cf.outputs)
    outputs.setdefault("w", np.zeros(1))
    if cf.prefilter is None:
        return outputs, cf.den
    fn, fd = cf.prefilter
    diff = np.polysub(np.concatenate([np.zeros(fd.size - fn.size), fn]), fd)
    out = {k: trim(np.polymul(v, fd)) for k, v in outputs.items()}
    for k in ("u", "w"):
        out[f"{k}_r"] = trim(np.polymul(outputs[k], diff)) if np.any(diff) else np.zeros(1)
    return out, trim(np.polymul(cf.den, fd))


class DiscreteController:
    """A controller realised at a fixed period; build it with :func:`build_controller`.

    It steps a realisation and reports the terms it was told to: nothing here depends on
    the controller's kind.

    Attributes
    ----------
    spec : ControllerSpec
        What was built (for :meth:`describe`).
    dt_s : float
        Loop period [s].
    u_limit_rad : float
        Aileron limit [rad]; the output is clipped to +-u_limit_rad and the state follows
        the clipped value (observer-form anti-windup, see
        ``companion.design.realise.antiwindup_gain``).
    params : dict of str to float
        The parameters actually used (defaults plus overrides).
    realisation : Realisation
        One input (the true error) or a
        :class:`~companion.design.realise.TwoInputRealisation` with inputs ``[r, y]``.
    terms : tuple of str
        The realisation's outputs reported in ``ControlStep.terms``.
    lead_s : float
        How far ahead of now the controller reads the reference [s]: 0 (it has no preview).
    """

    lead_s = 0.0

    def __init__(self, spec: ControllerSpec, realisation: Realisation, u_limit_rad: float,
                 terms: tuple[str, ...]) -> None:
        self.spec = spec
        self.dt_s = realisation.dt_s
        self.u_limit_rad = float(u_limit_rad)
        self.params = spec.effective_params()
        self.realisation = realisation
        self.terms = tuple(terms)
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
        self._term_rows = tuple((name, r.outputs.index(name)) for name in self.terms)
        self._w_row = r.outputs.index("w") if "w" in r.outputs else None
        self._last_u = 0.0
        self._ref_pending = False
        self.reset(0.0)

    def reset(self, u0_rad: float = 0.0, y0_rad: float | None = None) -> None:
        """Bumpless reset: set the state so that the output is ``u0_rad`` at zero error.

        ``u0_rad`` (e.g. the surface position when the companion engages) is clipped to
        the limits; a non-finite value counts as 0. For controllers with an integrator
        (``pi``, ``pi-ffc``, ``pi-ffc-2dof``) this is a steady state that holds ``u0`` for
        ever; the thesis's FFC has none, so its output starts at ``u0`` and relaxes.

        A controller with a reference pre-filter also starts it settled on a reference equal
        to the roll ``y0_rad``, so that the filtered reference leaves from where the aircraft
        is; by default (None) on the roll measured at the next step. Others ignore it.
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

    def step(self, r_rad: float, y_rad: float, r_ahead_rad: float | None = None) -> ControlStep:
        """Advance one period.

        Parameters
        ----------
        r_rad : float
            Reference roll angle [rad].
        y_rad : float
            Measured (true) roll angle [rad].
        r_ahead_rad : float, optional
            Unused: these controllers do not preview (``lead_s`` is 0); accepted so that every
            controller :func:`build_controller` returns steps alike (:class:`RollController`).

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
                assert self._x_ref is not None  # two inputs: a TwoInputRealisation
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
        terms = {name: float(out[i]) for name, i in self._term_rows}
        terms["saturated"] = 1.0 if u != u_unsat else 0.0
        terms["held"] = 0.0
        aug = y_rad + float(out[self._w_row]) if self._w_row is not None else math.nan
        return ControlStep(u_rad=u, u_unsat_rad=u_unsat, error_rad=e, augmented_rad=aug, terms=terms)

    def _held(self) -> ControlStep:
        terms = {name: math.nan for name in self.terms}
        terms["saturated"] = 0.0
        terms["held"] = 1.0
        return ControlStep(u_rad=self._last_u, u_unsat_rad=self._last_u, error_rad=math.nan,
                           augmented_rad=math.nan, terms=terms)

    def describe(self) -> dict[str, Any]:
        """JSON-able description: what was built, its discrete matrices, library versions."""
        r = self.realisation
        a_c, b_c, c_c, d_c = r.continuous_abcd
        two = isinstance(r, TwoInputRealisation)
        rows = [0] if self._w_row is None else [0, self._w_row]
        out: dict[str, Any] = {
            "kind": kind_name(self.spec.kind),
            "model": self.spec.model_name,
            "params": dict(self.params),
            "dt_s": self.dt_s,
            "method": "tustin" if r.method is DiscretisationMethod.TUSTIN else "zoh",
            "u_limit_rad": self.u_limit_rad,
            "input": ("[r_rad, y_rad] (reference, measured roll; the pre-filter acts on r)" if two
                      else "e_rad = r_rad - y_rad (true error)"),
            "outputs": ["u_rad", "w_rad"][: len(rows)],
            "A": r.a.tolist(),
            "B": r.b.tolist(),
            "C": r.c[rows].tolist(),
            "D": r.d[rows].tolist(),
            "H_antiwindup": r.h.tolist(),
            "x_reset_per_rad": r.x1.tolist(),
            "terms": {name: {"C": r.c[i].tolist(), "D": r.d[i].tolist()} for name, i in self._term_rows},
            "continuous": {"A": a_c.tolist(), "B": b_c.tolist(), "C": c_c[rows].tolist(), "D": d_c[rows].tolist()},
            "versions": {
                "python": platform.python_version(),
                "numpy": np.__version__,  # the one library the realisation computes with
            },
        }
        if isinstance(r, TwoInputRealisation):
            out["x_reference_per_rad"] = r.x_ref.tolist()
        return out


def build_controller(spec: ControllerSpec, dt_s: float, *,
                     u_limit_rad: float = math.radians(AILERON_LIMIT_DEG)) -> RollController:
    """Build a controller for a loop period: the registry entry's closed form, realised once.

    Parameters
    ----------
    spec : ControllerSpec
    dt_s : float
        Loop period [s] (e.g. 0.02 at 50 Hz).
    u_limit_rad : float
        Aileron limit [rad] (Table 2.1.2: 21.5 deg).

    Returns
    -------
    RollController
        Reset to zero output: a :class:`DiscreteController`, or what the entry's own ``build``
        makes (ff-2dof, see ``ControllerEntry.build``).

    Raises
    ------
    ConfigError
        For a non-positive or non-finite ``dt_s`` or ``u_limit_rad``.
    """
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise ConfigError("dt_s", f"must be a positive finite period, got {dt_s!r}")
    if not (math.isfinite(u_limit_rad) and u_limit_rad > 0.0):
        raise ConfigError("u_limit_rad", f"must be positive and finite, got {u_limit_rad!r}")
    e = entry(spec.kind)
    assert isinstance(spec.model, RollModel)
    if e.build is not None:  # a kind that is more than one closed form (ff-2dof) builds its own
        return e.build(spec.parameters, spec.model, float(dt_s), float(u_limit_rad))
    real = realise_closed_form(e.closed_form(spec.parameters, spec.model), float(dt_s))
    return DiscreteController(spec, real, u_limit_rad, e.terms)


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
        (e.g. ``tools.design.realise.zoh_plant``), aileron [rad] -> roll [rad].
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
