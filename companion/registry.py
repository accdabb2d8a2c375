"""The controller registry: one entry per controller kind (parameters, defaults, checks, closed form, terms, capabilities).

Every controller the companion can fly is one :class:`ControllerEntry` in :data:`ENTRIES`,
keyed by its name. The rest of the program reads the entry and never compares kinds: the CLI's ``--controller`` choices and help, the parameter validation of
``--param``, the closed form the tools analyse, the realisation that flies
(:func:`realise_closed_form`, stepped by ``companion.controller.DiscreteController``, which
knows nothing of kinds) and the terms recorded each tick. Numpy only: no python-control.

A controller is a closed form (:class:`ClosedForm`): outputs over one denominator on the
feedback input, the first the aileron ``u``, optionally ``w`` (the augmentation; the
recorded ``augmented_rad`` is ``y + w``) and the term signals; and optionally a reference
pre-filter ``F``, in which case ``u = K (F r - y)`` and the realisation takes ``[r, y]``
(its extra output ``r_f`` is the filtered reference). Without one, ``u = K (r - y)``.

How to add a kind
-----------------
Write its parameter record (a frozen dataclass of floats with ``as_dict``, the field names
being the ``--param`` names) and one :class:`ControllerEntry`, then :func:`register` it (the
built-in kinds are in :data:`ENTRIES` below, their names in :class:`ControllerKind`). The entry
says everything the program asks about a kind:

- ``kind``: its ``--controller`` name; ``summary``: one line for ``--help``;
- ``params_type``, ``defaults(model) -> params`` (a model is a
  :class:`~companion.design.models.RollModel`: its name and its transfer function's
  ``num``/``den``; raise :class:`NoDefaults` where there is no shipped design) and
  ``check(params)`` (raise ``ConfigError(name, message)``; finiteness and unknown names are
  checked for you);
- ``closed_form(params, model) -> ClosedForm`` (polynomials, see
  :mod:`companion.design.closed_forms`) and ``terms``, the outputs recorded each tick (besides
  ``u``; ``saturated`` and ``held`` are always added);
- its capabilities: ``build`` (a kind that is more than one linear closed form makes its own
  :class:`~companion.control_step.RollController`), ``design`` (a start-up design for a model
  with no shipped one, e.g. a model file), ``models`` (the models it flies, None: any) and
  ``preview`` (it reads the reference ahead: ``--preview``; its record has ``preview_s``).

Nothing else changes: the CLI's choices and help, ``--param``, the recording and the tests of
:mod:`companion.controller` read the registry.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from protocol.errors import ConfigError

from .control_step import RollController
from .design._poly import trim
from .design.closed_forms import ffc_closed_form, ffc_split_polys, pi_ffc_polys, prefilter_polys
from .design.models import Model, RollModel
from .design.params import (
    F16_PI,
    FRONTIER_THESIS_ROLL,
    PI_FFC_F16,
    PI_FFC_THESIS_ROLL,
    THESIS_FFC,
    THESIS_PI,
    FFCParams,
    PIDParams,
    PIFFCParams,
    PIGains,
    TwoDOFParams,
)
from .design.pi_rule import design_pi, design_pi_ffc, design_pid, pid_polys
from .design.realise import DiscretisationMethod, Realisation, realise, realise_two_dof
from .errors import CompanionError
from .ff2dof import FF2DOF_TERMS, FF2DOFParams, build_ff2dof
from .plan_control import PLAN_TERMS, PlanParams, build_plan_controller

__all__ = [
    "ControllerKind",
    "DEFAULT_KIND",
    "LINEAR_KINDS",
    "ClosedForm",
    "ControllerEntry",
    "NoDefaults",
    "ENTRIES",
    "entry",
    "register",
    "kind_names",
    "kind_name",
    "controller_kind",
    "parameters",
    "realise_closed_form",
]


class ControllerKind(str, enum.Enum):
    """The built-in kinds' names (values are the ``--controller`` names; :func:`register` adds others)."""

    PI = "pi"
    """PI on the true error (thesis section 3.2)."""
    PI_FFC_THESIS = "pi-ffc-thesis"
    """The thesis's FFC exactly (section 4.4): tracks its own augmented output, not the roll."""
    PI_FFC = "pi-ffc"
    """PI plus a zero-DC-gain parallel compensator: the true roll keeps integral action."""
    PI_FFC_2DOF = "pi-ffc-2dof"
    """``pi-ffc`` with a reference pre-filter, ``u = K (F r - y)``: the design on the
    settling-undershoot front that beats the thesis PI on both (``tools.design.frontier``)."""
    FF_2DOF = "ff-2dof"
    """Two degrees of freedom at the physical limit: the LP-optimal aileron for a step as a
    FIR on the reference changes, the model's prediction of the roll, and pi-ffc's loop on the
    difference (``companion.ff2dof``); 1.1-1.2 x the causal limit on the true roll."""
    PID = "pid"
    """PID designed for the model at start-up by the PID rule, the derivative on the measured roll
    and the reference weighted in the proportional part: phase lead where a PI's crossover is
    held low by a slow roll subsidence (any model)."""
    PLAN = "plan"
    """The aileron planned for the reference actually flown (a small LP, re-solved when the
    reference or the gain estimate changes, in a solver process), its predicted roll, and pi-ffc's
    loop on the difference (``companion.plan_control``); any model."""


def kind_name(kind: str) -> str:
    """A kind's ``--controller`` name as a plain string (a :class:`ControllerKind` or a name)."""
    return kind.value if isinstance(kind, ControllerKind) else str(kind)


DEFAULT_KIND = ControllerKind.PLAN
"""What the companion flies when no ``--controller`` is given."""


class NoDefaults(CompanionError, LookupError):
    """An entry has no shipped design for a model: every parameter must be given."""


@dataclass(frozen=True)
class ClosedForm:
    """A controller as polynomials (highest power first).

    Attributes
    ----------
    outputs : dict of str to ndarray
        Numerators over ``den`` on the feedback input (``r - y``, or ``F r - y`` with a
        pre-filter); the first is the aileron ``"u"``; ``"w"`` is the augmentation where
        the kind has one; the others are term signals. All proper over ``den``.
    den : ndarray
        The common denominator.
    prefilter : (ndarray, ndarray) or None
        ``(num, den)`` of a reference pre-filter ``F`` (stable, unit DC gain), or None.
    """

    outputs: dict[str, NDArray[np.float64]]
    den: NDArray[np.float64]
    prefilter: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None


P = TypeVar("P")


@dataclass(frozen=True)
class ControllerEntry(Generic[P]):
    """One controller kind: see the module docstring for each field."""

    kind: str
    summary: str
    params_type: type[P]
    defaults: Callable[[RollModel], P]
    check: Callable[[P], None]
    closed_form: Callable[[P, RollModel], ClosedForm]
    terms: tuple[str, ...]
    build: Callable[[P, RollModel, float, float], RollController] | None = None
    """For a kind that is not one linear closed form (``ff-2dof``: a FIR and a model besides
    its feedback): ``build(params, model, dt_s, u_limit_rad)`` makes the run-time controller;
    its ``closed_form`` is then the feedback loop's ``K`` (margins, robustness), not the
    reference response."""
    design: Callable[[RollModel], tuple[dict[str, float], str]] | None = None
    """The start-up design for a model without a shipped one (a model file): its parameters
    and a one-line account (printed at start-up); None: every parameter must be given."""
    models: tuple[str, ...] | None = None
    """The models the kind flies (e.g. the models its shipped tables are for); None: any."""
    preview: bool = False
    """Whether it reads the reference ahead (``--preview``; its record has ``preview_s``)."""

    @property
    def name(self) -> str:
        """The ``--controller`` name (a plain string)."""
        return kind_name(self.kind)

    @property
    def param_names(self) -> tuple[str, ...]:
        """The ``--param`` names, in the record's order."""
        return tuple(f.name for f in fields(self.params_type))  # type: ignore[arg-type]


# --- shared pieces ----------------------------------------------------------------------------

def _shipped(table: Mapping[Model, Any]) -> Callable[[RollModel], Any]:
    def defaults(model: RollModel) -> Any:
        for m, design in table.items():
            if model.name == m.value:
                return design
        raise NoDefaults(model.name)

    return defaults


def _positive(p: Any, *names: str) -> None:
    for n in names:
        v = getattr(p, n)
        if not v > 0.0:
            raise ConfigError(n, f"must be > 0, got {v}")


def _unit_interval(p: Any, name: str) -> None:
    v = getattr(p, name)
    if not 0.0 <= v <= 1.0:
        raise ConfigError(name, f"must be in [0, 1], got {v}")


def _no_check(_p: Any) -> None:
    return None


def _with_pi_terms(kp: float, cf: dict[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
    # The PI's proportional and integral parts of u, on the PI's own input e_aug:
    # p = kp e_aug, i = u - p (exact polynomials: the integral part is what remains of u).
    p = kp * cf["e_aug"]
    return {"u": cf["u"], "w": cf["w"], "e_aug": cf["e_aug"], "p": p, "i": trim(np.polysub(cf["u"], p))}


# --- the entries ------------------------------------------------------------------------------

def _pi_closed_form(p: PIGains, _model: RollModel) -> ClosedForm:
    den = np.array([1.0, 0.0])
    return ClosedForm({"u": np.array([p.kp, p.ki]), "p": p.kp * den, "i": np.array([p.ki])}, den)


def _ffc_defaults(model: RollModel) -> FFCParams:
    g = _shipped({Model.THESIS_ROLL: THESIS_PI, Model.F16_LATERAL: F16_PI})(model)
    return FFCParams(kp=g.kp, ki=g.ki, **THESIS_FFC)


def _ffc_check(p: FFCParams) -> None:
    _positive(p, "a1", "a2", "b1", "b2", "L")


def _ffc_closed_form(p: FFCParams, model: RollModel) -> ClosedForm:
    split = ffc_split_polys(model.num, model.den, (p.a1, p.a2), (p.b1, p.b2))
    cf = ffc_closed_form([p.kp, p.ki], [1.0, 0.0], split, p.L)
    return ClosedForm({"u": cf["u"], "w": cf["w"], "v": cf["v"]}, cf["den"])


def _pi_ffc_check(p: PIFFCParams) -> None:
    _unit_interval(p, "beta")


def _pi_ffc_closed_form(p: PIFFCParams, model: RollModel) -> ClosedForm:
    cf = pi_ffc_polys(p.kp, p.ki, model.num, model.den, p.beta)
    return ClosedForm(_with_pi_terms(p.kp, cf), cf["den"])


def _two_dof_defaults(model: RollModel) -> TwoDOFParams:
    if model.name == Model.THESIS_ROLL.value:
        return FRONTIER_THESIS_ROLL
    # f16-lateral's roll loop is minimum phase: its pi-ffc, no pre-filter.
    k = _shipped({Model.F16_LATERAL: PI_FFC_F16})(model)
    return TwoDOFParams(kp=k.kp, ki=k.ki, beta=k.beta, tz=0.0, tp=0.0, zeta=1.0)


def _two_dof_check(p: TwoDOFParams) -> None:
    _unit_interval(p, "beta")
    _positive(p, "zeta")
    for n in ("tz", "tp"):
        if not getattr(p, n) >= 0.0:
            raise ConfigError(n, f"must be >= 0, got {getattr(p, n)}")
    if p.tp == 0.0 and p.tz != 0.0:
        raise ConfigError("tz", f"must be 0 when tp = 0 (the pre-filter would be improper), got {p.tz}")


def _two_dof_closed_form(p: TwoDOFParams, model: RollModel) -> ClosedForm:
    cf = pi_ffc_polys(p.kp, p.ki, model.num, model.den, p.beta)
    return ClosedForm(_with_pi_terms(p.kp, cf), cf["den"], prefilter_polys(p.tz, p.tp, p.zeta))


def _ff_2dof_defaults(_model: RollModel) -> FF2DOFParams:
    return FF2DOFParams()


def _ff_2dof_check(p: FF2DOFParams) -> None:
    _unit_interval(p, "beta")
    _positive(p, "kp")
    for n in ("ki", "preview_s"):
        if not getattr(p, n) >= 0.0:
            raise ConfigError(n, f"must be >= 0, got {getattr(p, n)}")


def _ff_2dof_closed_form(p: FF2DOFParams, model: RollModel) -> ClosedForm:
    # the feedback loop only (what closes around the aircraft): pi-ffc's K on y_ff - y
    cf = pi_ffc_polys(p.kp, p.ki, model.num, model.den, p.beta)
    return ClosedForm(_with_pi_terms(p.kp, cf), cf["den"])


def _ff_2dof_build(p: FF2DOFParams, model: RollModel, dt_s: float, u_limit_rad: float) -> RollController:
    return build_ff2dof(p, dt_s, u_limit_rad, model_name=model.name)


def _plan_closed_form(p: PlanParams, model: RollModel) -> ClosedForm:
    # the feedback loop only, as ff-2dof's: pi-ffc's K on y_pred - y
    cf = pi_ffc_polys(p.kp, p.ki, model.num, model.den, p.beta)
    return ClosedForm(_with_pi_terms(p.kp, cf), cf["den"])


def _plan_defaults(model: RollModel) -> PlanParams:
    # the feedback is pi-ffc's for the model (shipped, or designed at start-up by the PI rule)
    k = parameters(ControllerKind.PI_FFC, model)
    return PlanParams(kp=k.kp, ki=k.ki, beta=k.beta)


def _plan_check(p: PlanParams) -> None:
    _unit_interval(p, "beta")
    for n, lo, hi in (("preview_s", 0.0, 120.0), ("plan_delay_s", 0.0, 2.0), ("horizon_s", 5.0, 120.0),
                      ("undershoot_budget", 0.0, 1.0), ("gain_replan", 0.0, 1.0), ("amplitude_deg", 0.2, 180.0),
                      ("bank_limit_deg", 0.0, 90.0)):
        v = getattr(p, n)
        if not lo <= v <= hi:
            raise ConfigError(n, f"must be within {lo:g}..{hi:g}, got {v:g}")


def _plan_build(p: PlanParams, model: RollModel, dt_s: float, u_limit_rad: float) -> RollController:
    return build_plan_controller(p, model.num, model.den, dt_s, u_limit_rad, model_name=model.name)


def _pid_closed_form(p: PIDParams, _model: RollModel) -> ClosedForm:
    # K = [(kp tf + kd) s^2 + (kp + ki tf) s + ki] / [tf s^2 + s], and its three parts over the same
    # denominator: p = kp, i = ki (tf s + 1), d = kd s^2. The set-point weighting is the pre-filter
    # F = (b kp + ki / s) / K = (b kp s + ki)(tf s + 1) / num(K): K F r is b kp r + ki r / s (unit DC
    # gain; stable, as K's zeros are the rule's left-half-plane pair)
    u, den = pid_polys(p.kp, p.ki, p.kd, p.tf_s)
    f_num = np.asarray(np.polymul([p.b * p.kp, p.ki], [p.tf_s, 1.0]), dtype=np.float64)
    return ClosedForm({"u": u, "p": p.kp * den, "i": np.array([p.ki * p.tf_s, p.ki]),
                       "d": np.array([p.kd, 0.0, 0.0])}, den, (f_num, u))


def _pid_check(p: PIDParams) -> None:
    _positive(p, "tf_s")
    _unit_interval(p, "b")
    if not np.all(np.roots(pid_polys(p.kp, p.ki, p.kd, p.tf_s)[0]).real < 0):
        raise ConfigError("kd", "kp, ki, kd and tf_s put a zero of the PID in the right half plane "
                                "(its set-point pre-filter would be unstable)")


def _design_pid(model: RollModel) -> tuple[dict[str, float], str]:
    params, text = _design_pid_once(tuple(model.num), tuple(model.den))
    return dict(params), text


@functools.lru_cache(maxsize=64)
def _design_pid_once(num: tuple[float, ...], den: tuple[float, ...]) -> tuple[dict[str, float], str]:
    # the rule's search takes a few tenths of a second on a model with a right-half-plane zero, and
    # the tools ask for every kind's parameters many times: each model is designed once
    return design_pid(num, den)


def _design_pi(model: RollModel) -> tuple[dict[str, float], str]:
    return design_pi(model.num, model.den)


def _design_pi_ffc(model: RollModel) -> tuple[dict[str, float], str]:
    return design_pi_ffc(model.num, model.den)


ENTRIES: dict[str, ControllerEntry[Any]] = {
    e.name: e
    for e in (
        ControllerEntry(
            kind=ControllerKind.PI,
            summary="PI, kp 0.223 ki 0.0143 (thesis section 3.2, MATLAB pidtune) on thesis-roll; "
                    "gains tuned from the model for f16-lateral.",
            params_type=PIGains,
            defaults=_shipped({Model.THESIS_ROLL: THESIS_PI, Model.F16_LATERAL: F16_PI}),
            check=_no_check,
            closed_form=_pi_closed_form,
            terms=("p", "i"),
            design=_design_pi,
        ),
        ControllerEntry(
            kind=ControllerKind.PI_FFC_THESIS,
            summary="the thesis's structure exactly: PI + Gc + feed-forward compensator G1 (G2 + L), "
                    "parameters kp ki a1 a2 b1 b2 L (defaults 0.223 0.0143 5 1 6 10 100). NOTE: its "
                    '"perfect tracking" is of the augmented signal y + L G1 v, not of the roll angle; '
                    "on the true roll angle a step settles near 0.2 % of the reference (L = 100).",
            params_type=FFCParams,
            defaults=_ffc_defaults,
            check=_ffc_check,
            closed_form=_ffc_closed_form,
            terms=("v", "w"),
        ),
        ControllerEntry(
            kind=ControllerKind.PI_FFC,
            summary="PI + a parallel compensator with ZERO DC GAIN (a reflected-zero model minus the "
                    "plant), so the true roll angle keeps integral action and tracks the reference; "
                    "parameters kp ki beta.",
            params_type=PIFFCParams,
            defaults=_shipped({Model.THESIS_ROLL: PI_FFC_THESIS_ROLL, Model.F16_LATERAL: PI_FFC_F16}),
            check=_pi_ffc_check,
            closed_form=_pi_ffc_closed_form,
            terms=("e_aug", "p", "i", "w"),
            design=_design_pi_ffc,
        ),
        ControllerEntry(
            kind=ControllerKind.PI_FFC_2DOF,
            summary="pi-ffc with a reference pre-filter F, u = K (F r - y): parameters kp ki beta "
                    "and F's tz tp zeta (thesis-roll: the settling-undershoot front's design, which "
                    "beats the thesis PI on both).",
            params_type=TwoDOFParams,
            defaults=_two_dof_defaults,
            check=_two_dof_check,
            closed_form=_two_dof_closed_form,
            terms=("e_aug", "p", "i", "w", "r_f"),
        ),
        ControllerEntry(
            kind=ControllerKind.FF_2DOF,
            summary="two degrees of freedom at the physical limit: the LP-optimal aileron for a reference "
                    "step (smoothed) applied to every reference change as a FIR, the nominal model's "
                    "prediction y_ff of the roll, and pi-ffc's loop (kp ki beta) on y_ff - y; a 30 deg step "
                    "settles in about 12 s at 1.1-1.2 x the causal limit. preview_s > 0 (--preview) looks "
                    "ahead on a planned reference and pre-acts. Tables for thesis-roll only.",
            params_type=FF2DOFParams,
            defaults=_ff_2dof_defaults,
            check=_ff_2dof_check,
            closed_form=_ff_2dof_closed_form,
            terms=FF2DOF_TERMS,
            build=_ff_2dof_build,
            models=(Model.THESIS_ROLL.value,),  # its shipped feed-forward tables
            preview=True,
        ),
        ControllerEntry(
            kind=ControllerKind.PID,
            summary="PID, kp ki kd tf_s b, designed for the model at start-up (any model, none shipped): "
                    "phase margin 60 deg at the crossover that maximises ki, Td = Ti/4, tf = Td/10; the "
                    "derivative acts on the measured roll and the proportional part on b r - y (b 0.5), so "
                    "a step neither kicks the aileron nor overshoots by the controller's zeros. Its phase "
                    "lead lets an aircraft with a slow roll subsidence (a pole near the crossover a PI is "
                    "held below) roll quickly. For minimum-phase roll: on a right-half-plane zero "
                    "(thesis-roll) it is slow, use the FFC kinds.",
            params_type=PIDParams,
            defaults=_shipped({}),
            check=_pid_check,
            closed_form=_pid_closed_form,
            terms=("p", "i", "d", "r_f"),
            design=_design_pid,
        ),
        ControllerEntry(
            kind=ControllerKind.PLAN,
            summary="the aileron planned for the reference actually flown, on ANY model (thesis-roll, "
                    "f16-lateral, a model file, an identified model): the constrained optimum for the "
                    "actuator (21.5 deg, 80 deg/s, 0.0495 s lag) from the model's state, re-planned when "
                    "the reference or the in-flight gain estimate changes (a small LP in a solver process; "
                    "a late solve keeps the plan in force), the model's predicted roll, and pi-ffc's loop "
                    "(kp ki beta) on prediction - roll. Non-minimum-phase roll (thesis-roll): the settling "
                    "time whose undershoot is 8 % of a 30 deg step (about 12 s), near the causal limit at "
                    "any step size; minimum phase (f16-lateral): the fastest step the actuator allows. "
                    "--preview S plans a --reference-file S seconds ahead.",
            params_type=PlanParams,
            defaults=_plan_defaults,
            check=_plan_check,
            closed_form=_plan_closed_form,
            terms=PLAN_TERMS,
            build=_plan_build,
            preview=True,
        ),
    )
}
"""One entry per kind."""

LINEAR_KINDS: tuple[ControllerKind, ...] = tuple(ControllerKind(k) for k, e in ENTRIES.items() if e.build is None)
"""The built-in kinds whose whole controller is their closed form (its reference response is
``(K + K_r) G / (1 + K G)``); the others build their own (:attr:`ControllerEntry.build`)."""

_missing = [k.value for k in ControllerKind if k.value not in ENTRIES]
if _missing:  # pragma: no cover - a programming error, caught by any test run
    raise RuntimeError(f"controller kinds without a registry entry: {', '.join(_missing)}")


# --- using the registry -----------------------------------------------------------------------

def kind_names() -> list[str]:
    """Every registered kind's name, in registration order (the ``--controller`` choices)."""
    return list(ENTRIES)


def register(e: ControllerEntry[Any]) -> None:
    """Add a kind: its entry (see the module docstring); ``ValueError`` if the name is taken."""
    if e.name in ENTRIES:
        raise ValueError(f"controller kind {e.name!r} is already registered")
    ENTRIES[e.name] = e


def controller_kind(kind: str) -> str:
    """A registered kind: the :class:`ControllerKind` of a built-in one, else its name;
    ``ConfigError`` naming ``controller`` for an unknown one."""
    name = kind_name(kind)
    if name not in ENTRIES:
        raise ConfigError("controller", f"unknown controller {name!r}; known: {', '.join(ENTRIES)}")
    try:
        return ControllerKind(name)
    except ValueError:
        return name


def entry(kind: str) -> ControllerEntry[Any]:
    """The registry entry of a kind."""
    return ENTRIES[kind_name(controller_kind(kind))]


def parameters(kind: str, model: RollModel, overrides: Mapping[str, Any] | None = None) -> Any:
    """The typed, validated parameters of a kind for a model: its defaults updated with ``overrides``.

    Raises
    ------
    ConfigError
        Naming the parameter: unknown for the kind (the message lists the allowed ones), not
        a finite number, or refused by the entry's check; naming ``model`` when the kind does
        not fly the model, or has no design for it and not every parameter was given.
    """
    e = entry(kind)
    if e.models is not None and model.name not in e.models:
        raise ConfigError("model", f"{e.name} flies {', '.join(e.models)} only, not {model.name!r}; "
                                   "choose another --controller")
    names = e.param_names
    clean: dict[str, float] = {}
    for key, value in dict(overrides or {}).items():
        if key not in names:
            raise ConfigError(key, f"unknown parameter for {e.name}; allowed: {', '.join(names)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(key, f"must be a number, got {value!r}") from None
        if not math.isfinite(v):
            raise ConfigError(key, f"must be finite, got {v}")
        clean[key] = v
    try:
        base = {f.name: float(getattr(e.defaults(model), f.name)) for f in fields(e.params_type)}
    except NoDefaults:
        base = {}
        if e.design is not None:
            try:
                base, _text = e.design(model)
            except ValueError as exc:
                raise ConfigError("model", f"cannot design {e.name} for {model.name!r}: {exc}") from None
        missing = [n for n in names if n not in clean and n not in base]
        if missing:
            raise ConfigError("model", f"{e.name} has no shipped design for model {model.name!r}; "
                                       f"give every parameter (missing: {', '.join(missing)})") from None
    base.update(clean)
    p = e.params_type(**base)
    e.check(p)
    return p


def realise_closed_form(cf: ClosedForm, dt_s: float,
                        method: DiscretisationMethod = DiscretisationMethod.TUSTIN) -> Realisation:
    """Realise a closed form at a loop period: input ``e = r - y``, or ``[r, y]`` with a pre-filter."""
    if cf.prefilter is None:
        return realise(cf.outputs, cf.den, dt_s, method)
    return realise_two_dof(cf.outputs, cf.den, cf.prefilter[0], cf.prefilter[1], dt_s, method)
