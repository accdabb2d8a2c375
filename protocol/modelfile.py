"""Aircraft model files: one TOML format for a roll model, parsed and validated, no I/O.

A model file describes how the aileron moves the roll angle, as a transfer function or as a state
space, and optionally the aileron actuator. Both processes read it (the plant flies it, the companion
designs for it), so it lives here; each edge reads the file's text and hands it to
:func:`parse_model_text` (or an already-parsed table to :func:`parse_model`).

Format (units are part of the format and stated in the file)::

    name = "my-aircraft"                 # required, a short label
    description = "..."                  # optional, free text

    [transfer_function]                  # either this ...
    num = [1.202, -0.3684, -5.064, 1.2685]   # aileron [deg] -> roll angle [deg],
    den = [1.0, 1.551, 4.848, 3.25, 0.199]   # descending powers of s

    [state_space]                        # ... or this (exactly one of the two)
    A = [[...], ...]                     # n x n
    B = [[...], ...]                     # n x m (one column per input)
    C = [[...], ...]                     # p x n (one row per output)
    D = [[...], ...]                     # p x m (optional, zeros)
    states = ["beta", "phi", ...]        # optional labels
    inputs = ["aileron", "rudder"]       # m names
    input_units = ["deg", "deg"]         # "deg" or "rad" each
    outputs = ["beta", "phi", ...]       # p names
    output_units = ["rad", "rad", ...]   # "deg", "rad", "deg/s" or "rad/s" each
    aileron = "aileron"                  # which input is the aileron
    roll = "phi"                         # which output is the roll angle (deg or rad)
    roll_rate = "p"                      # optional: outputs ATTITUDE takes the rates and yaw from
    yaw = "psi"
    yaw_rate = "r"

    [actuator]                           # optional; default thesis Table 2.1.2
    lag_s = 0.0495                       # first-order lag time constant [s] (0: none)
    rate_deg_s = 80.0                    # rate limit [deg/s]
    limit_deg = 21.5                     # deflection limit [deg]

    allow_unstable = false               # optional: accept poles in the right half plane
    airspeed_m_s = 46.3                  # optional: the airspeed the model holds at (identified at);
                                         # the companion scales its loop by this / measured airspeed
    controller = "pid"                   # optional: the companion's default controller kind for the
                                         # model (tools identify writes the kind it validated)

Validation (:class:`ModelFileError`, a :class:`~protocol.errors.ConfigError` whose option is the
offending key): unknown keys, missing or malformed fields, inconsistent dimensions, non-finite
numbers, an improper transfer function (more zeros than poles), a zero leading denominator
coefficient, and poles in the open right half plane (unless ``allow_unstable = true``; poles on the
imaginary axis, such as a heading integrator, are accepted).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol.errors import ConfigError

__all__ = [
    "ModelFileError",
    "ActuatorSpec",
    "DEFAULT_ACTUATOR",
    "TransferFunctionModel",
    "StateSpaceModel",
    "ModelFile",
    "BUILTIN_MODEL_PACKAGE",
    "BUILTIN_MODEL_NAMES",
    "parse_model",
    "parse_model_text",
    "dump_model",
    "is_model_path",
]

#: Package holding the built-in models as ``<name>.toml`` (read with importlib.resources at an edge).
BUILTIN_MODEL_PACKAGE = "protocol.models"
#: Names of the built-in model files.
BUILTIN_MODEL_NAMES = ("thesis-roll", "f16-lateral")

_ANGLE_UNITS = ("deg", "rad")
_OUTPUT_UNITS = ("deg", "rad", "deg/s", "rad/s")
_STABILITY_TOL = 1e-9  # a pole's real part above this (relative to 1 + |pole|) is unstable


class ModelFileError(ConfigError):
    """A model file is invalid; ``option`` is the offending key (``state_space.B``, ...)."""


@dataclass(frozen=True)
class ActuatorSpec:
    """The aileron actuator: first-order lag [s], rate limit [deg/s], deflection limit [deg]."""

    lag_s: float = 0.0495
    rate_deg_s: float = 80.0
    limit_deg: float = 21.5


#: Thesis Table 2.1.2, aileron row: 0.0495 s lag, 80 deg/s, +-21.5 deg.
DEFAULT_ACTUATOR = ActuatorSpec()


@dataclass(frozen=True)
class TransferFunctionModel:
    """``roll [deg] / aileron [deg] = num(s) / den(s)``, descending powers of s."""

    num: tuple[float, ...]
    den: tuple[float, ...]


@dataclass(frozen=True)
class StateSpaceModel:
    """``x' = A x + B u, y = C x + D u`` with named inputs and outputs and their units."""

    A: tuple[tuple[float, ...], ...]
    B: tuple[tuple[float, ...], ...]
    C: tuple[tuple[float, ...], ...]
    D: tuple[tuple[float, ...], ...]
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    input_units: tuple[str, ...]
    outputs: tuple[str, ...]
    output_units: tuple[str, ...]
    aileron: str
    roll: str
    roll_rate: str | None = None
    yaw: str | None = None
    yaw_rate: str | None = None

    @property
    def aileron_index(self) -> int:
        return self.inputs.index(self.aileron)

    @property
    def roll_index(self) -> int:
        return self.outputs.index(self.roll)

    def output_index(self, name: str | None) -> int | None:
        return None if name is None else self.outputs.index(name)


@dataclass(frozen=True)
class ModelFile:
    """A validated model file.

    Attributes
    ----------
    name
        Its label.
    model
        The dynamics: a :class:`TransferFunctionModel` or a :class:`StateSpaceModel`.
    actuator
        The aileron actuator (thesis Table 2.1.2 unless the file says otherwise).
    description
        Free text.
    allow_unstable
        The file accepts right-half-plane poles on purpose.
    source
        Where it was read from (a path or ``builtin:<name>``), for messages; not part of the format.
    """

    name: str
    model: TransferFunctionModel | StateSpaceModel
    actuator: ActuatorSpec = DEFAULT_ACTUATOR
    description: str = ""
    allow_unstable: bool = False
    airspeed_m_s: float | None = None  # the reference airspeed: the model holds at it
    controller: str | None = None  # the companion's default kind for the model (identify: the kind it validated)
    source: str = field(default="", compare=False)

    def roll_tf(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``(num, den)`` of roll angle [deg] per aileron [deg], descending powers of s.

        For a state space: the aileron-to-roll channel with units converted, reduced to its
        controllable and observable part (so that a heading integrator that the roll does not see,
        as in the F-16 lateral model, does not appear as a pole) via a staircase reduction.
        """
        m = self.model
        if isinstance(m, TransferFunctionModel):
            return m.num, m.den
        a, b, c, d = _roll_channel(m)
        a, b, c = _minimal(a, b, c)
        n = a.shape[0]
        if n == 0:
            return (float(d),), (1.0,)
        den = np.poly(a)
        # num(s) = det(sI - A + B C) - det(sI - A) + D det(sI - A)  (SISO identity)
        num = np.poly(a - b @ c) - den + d * den
        num = _trim(num)
        return tuple(float(x) for x in num), tuple(float(x) for x in den)


def _roll_channel(m: StateSpaceModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    a = np.array(m.A, dtype=float)
    ju, jy = m.aileron_index, m.roll_index
    b = np.array(m.B, dtype=float)[:, [ju]]
    c = np.array(m.C, dtype=float)[[jy], :]
    d = float(np.array(m.D, dtype=float)[jy, ju])
    scale = (1.0 if m.output_units[jy] == "deg" else 180.0 / math.pi) / (
        1.0 if m.input_units[ju] == "deg" else 180.0 / math.pi
    )
    return a, b, c * scale, d * scale


def _minimal(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float = 1e-10
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Hand-written because protocol must not import python-control (whose minreal needs slycot for
    # state space): keep the controllable subspace (orthonormal basis of the Krylov space of A, B),
    # then the observable part of that (the dual).
    def controllable(
        a: np.ndarray, b: np.ndarray, c: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = a.shape[0]
        if n == 0:
            return a, b, c
        k = np.hstack([np.linalg.matrix_power(a, i) @ b for i in range(n)])
        u, s, _ = np.linalg.svd(k)
        r = int(np.sum(s > tol * max(1.0, s[0])))
        t = u[:, :r]
        return t.T @ a @ t, t.T @ b, c @ t

    a, b, c = controllable(a, b, c)
    at, ct_, bt = controllable(a.T, c.T, b.T)
    return at.T, bt.T, ct_.T


def _trim(p: np.ndarray) -> np.ndarray:
    scale = float(np.max(np.abs(p))) if p.size else 0.0
    nz = np.nonzero(np.abs(p) > 1e-12 * max(scale, 1e-300))[0]
    return p[nz[0] :] if nz.size else np.zeros(1)


# -- parsing ---------------------------------------------------------------------------------------
def _err(key: str, message: str) -> ModelFileError:
    return ModelFileError(key, message)


def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _err(key, f"must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise _err(key, f"must be finite, got {v!r}")
    return x


def _vector(key: str, v: Any, *, min_len: int = 1) -> tuple[float, ...]:
    if not isinstance(v, list):
        raise _err(key, f"must be a list of numbers, got {v!r}")
    if len(v) < min_len:
        raise _err(key, f"must have at least {min_len} element(s), got {len(v)}")
    return tuple(_number(f"{key}[{i}]", x) for i, x in enumerate(v))


def _matrix(key: str, v: Any, rows: int | None, cols: int | None) -> tuple[tuple[float, ...], ...]:
    if not isinstance(v, list) or not all(isinstance(r, list) for r in v):
        raise _err(key, f"must be a list of rows (lists of numbers), got {v!r}")
    if rows is not None and len(v) != rows:
        raise _err(key, f"must have {rows} row(s), got {len(v)}")
    out = []
    for i, r in enumerate(v):
        if cols is not None and len(r) != cols:
            raise _err(key, f"row {i} must have {cols} column(s), got {len(r)}")
        out.append(tuple(_number(f"{key}[{i}][{j}]", x) for j, x in enumerate(r)))
    if out and cols is None and len({len(r) for r in out}) != 1:
        raise _err(key, "rows have different lengths")
    return tuple(out)


def _names(key: str, v: Any, n: int) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
        raise _err(key, f"must be a list of non-empty strings, got {v!r}")
    if len(v) != n:
        raise _err(key, f"must have {n} name(s), got {len(v)}")
    if len(set(v)) != len(v):
        raise _err(key, f"names must be unique, got {v!r}")
    return tuple(v)


def _units(key: str, v: Any, n: int, allowed: Sequence[str]) -> tuple[str, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise _err(key, f"must be a list of {n} unit(s), got {v!r}")
    for i, u in enumerate(v):
        if u not in allowed:
            raise _err(f"{key}[{i}]", f"unit must be one of {', '.join(allowed)}, got {u!r}")
    return tuple(v)


def _reject_unknown(key: str, table: Mapping[str, Any], known: Sequence[str]) -> None:
    for k in table:
        if k not in known:
            where = f"{key}.{k}" if key else k
            raise _err(where, f"unknown key (known: {', '.join(known)})")


def _check_poles(key: str, poles: np.ndarray, allow_unstable: bool) -> None:
    bad = [p for p in poles if p.real > _STABILITY_TOL * (1.0 + abs(p))]
    if bad and not allow_unstable:
        listed = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" if p.imag else f"{p.real:.4g}" for p in bad)
        raise _err(
            key,
            f"the model is unstable: pole(s) {listed} in the right half plane (a sign error in the "
            "denominator or A?); set allow_unstable = true if that is meant",
        )


def _parse_tf(t: Any, allow_unstable: bool) -> TransferFunctionModel:
    if not isinstance(t, dict):
        raise _err("transfer_function", f"must be a table, got {t!r}")
    _reject_unknown("transfer_function", t, ("num", "den"))
    for k in ("num", "den"):
        if k not in t:
            raise _err(f"transfer_function.{k}", "missing (descending powers of s)")
    num = _vector("transfer_function.num", t["num"])
    den = _vector("transfer_function.den", t["den"])
    if den[0] == 0.0:
        raise _err("transfer_function.den", "leading coefficient must be non-zero")
    while len(num) > 1 and num[0] == 0.0:
        num = num[1:]
    if all(x == 0.0 for x in num):
        raise _err("transfer_function.num", "is all zeros: the aileron would not move the roll")
    if len(num) > len(den):
        raise _err(
            "transfer_function.num",
            f"improper model: numerator degree {len(num) - 1} exceeds denominator degree "
            f"{len(den) - 1} (a physical aileron-to-roll response has at least as many poles as zeros)",
        )
    _check_poles("transfer_function.den", np.roots(den), allow_unstable)
    return TransferFunctionModel(num=num, den=den)


_SS_KEYS = (
    "A", "B", "C", "D", "states", "inputs", "input_units", "outputs", "output_units",
    "aileron", "roll", "roll_rate", "yaw", "yaw_rate",
)  # fmt: skip


def _parse_ss(t: Any, allow_unstable: bool) -> StateSpaceModel:
    if not isinstance(t, dict):
        raise _err("state_space", f"must be a table, got {t!r}")
    _reject_unknown("state_space", t, _SS_KEYS)
    for k in ("A", "B", "C", "inputs", "input_units", "outputs", "output_units", "aileron", "roll"):
        if k not in t:
            raise _err(f"state_space.{k}", "missing")
    a = _matrix("state_space.A", t["A"], None, None)
    n = len(a)
    if n == 0 or len(a[0]) != n:
        raise _err("state_space.A", f"must be square and non-empty, got {n} x {len(a[0]) if a else 0}")
    b = _matrix("state_space.B", t["B"], n, None)
    m = len(b[0])
    c = _matrix("state_space.C", t["C"], None, n)
    p = len(c)
    if p == 0:
        raise _err("state_space.C", "must have at least one row")
    d = _matrix("state_space.D", t["D"], p, m) if "D" in t else tuple((0.0,) * m for _ in range(p))
    states = _names("state_space.states", t["states"], n) if "states" in t else tuple(
        f"x{i + 1}" for i in range(n)
    )
    inputs = _names("state_space.inputs", t["inputs"], m)
    outputs = _names("state_space.outputs", t["outputs"], p)
    in_units = _units("state_space.input_units", t["input_units"], m, _ANGLE_UNITS)
    out_units = _units("state_space.output_units", t["output_units"], p, _OUTPUT_UNITS)

    def pick(key: str, names: tuple[str, ...], units: tuple[str, ...], allowed: Sequence[str]) -> str | None:
        v = t.get(key)
        if v is None:
            return None
        if not isinstance(v, str) or v not in names:
            raise _err(f"state_space.{key}", f"must name one of {', '.join(names)}, got {v!r}")
        u = units[names.index(v)]
        if u not in allowed:
            raise _err(f"state_space.{key}", f"{v!r} has unit {u!r}; needs one of {', '.join(allowed)}")
        return v

    aileron = pick("aileron", inputs, in_units, _ANGLE_UNITS)
    roll = pick("roll", outputs, out_units, _ANGLE_UNITS)
    roll_rate = pick("roll_rate", outputs, out_units, ("deg/s", "rad/s"))
    yaw = pick("yaw", outputs, out_units, _ANGLE_UNITS)
    yaw_rate = pick("yaw_rate", outputs, out_units, ("deg/s", "rad/s"))
    assert aileron is not None and roll is not None  # required keys, checked present above
    _check_poles("state_space.A", np.linalg.eigvals(np.array(a)), allow_unstable)
    ss = StateSpaceModel(
        A=a, B=b, C=c, D=d, states=states, inputs=inputs, input_units=in_units, outputs=outputs,
        output_units=out_units, aileron=aileron, roll=roll, roll_rate=roll_rate, yaw=yaw,
        yaw_rate=yaw_rate,
    )  # fmt: skip
    a_r, b_r, c_r, d_r = _roll_channel(ss)
    if not np.any(c_r) and d_r == 0.0 or not np.any(b_r) and d_r == 0.0:
        raise _err("state_space", f"the aileron {aileron!r} does not move the roll {roll!r}")
    return ss


def _parse_actuator(t: Any) -> ActuatorSpec:
    if not isinstance(t, dict):
        raise _err("actuator", f"must be a table, got {t!r}")
    _reject_unknown("actuator", t, ("lag_s", "rate_deg_s", "limit_deg"))
    vals = {}
    for k, default in (("lag_s", 0.0495), ("rate_deg_s", 80.0), ("limit_deg", 21.5)):
        v = _number(f"actuator.{k}", t.get(k, default))
        if k == "lag_s" and not 0.0 <= v <= 10.0:
            raise _err(f"actuator.{k}", f"must be in [0, 10] s, got {v}")
        if k != "lag_s" and not v > 0.0:
            raise _err(f"actuator.{k}", f"must be > 0, got {v}")
        vals[k] = v
    return ActuatorSpec(**vals)


def parse_model(table: Mapping[str, Any], *, source: str = "") -> ModelFile:
    """Validate a parsed TOML table; return the :class:`ModelFile`.

    Raises
    ------
    ModelFileError
        Naming the offending key, for any of the faults listed in the module docstring.
    """
    if not isinstance(table, Mapping):
        raise _err("model", f"must be a table, got {type(table).__name__}")
    _reject_unknown(
        "", table, ("name", "description", "transfer_function", "state_space", "actuator", "allow_unstable",
                    "airspeed_m_s", "controller")
    )
    name = table.get("name")
    if not isinstance(name, str) or not name.strip():
        raise _err("name", "missing or empty (a short label for the model)")
    desc = table.get("description", "")
    if not isinstance(desc, str):
        raise _err("description", f"must be a string, got {desc!r}")
    allow = table.get("allow_unstable", False)
    if not isinstance(allow, bool):
        raise _err("allow_unstable", f"must be true or false, got {allow!r}")
    airspeed = None
    if "airspeed_m_s" in table:
        airspeed = _number("airspeed_m_s", table["airspeed_m_s"])
        if not 1.0 <= airspeed <= 1000.0:
            raise _err("airspeed_m_s", f"must be an airspeed of 1..1000 m/s, got {airspeed:g}")
    controller = table.get("controller")
    if controller is not None and not (isinstance(controller, str) and controller.strip()
                                       and all(c.isalnum() or c == "-" for c in controller)):
        raise _err("controller", f"must be a controller kind's name, such as \"pid\", got {controller!r}")
    has_tf, has_ss = "transfer_function" in table, "state_space" in table
    if has_tf == has_ss:
        raise _err(
            "transfer_function",
            "give exactly one of [transfer_function] and [state_space]"
            + (" (both given)" if has_tf else " (neither given)"),
        )
    model = _parse_tf(table["transfer_function"], allow) if has_tf else _parse_ss(table["state_space"], allow)
    act = _parse_actuator(table["actuator"]) if "actuator" in table else DEFAULT_ACTUATOR
    return ModelFile(name=name, model=model, actuator=act, description=desc, allow_unstable=allow,
                     airspeed_m_s=airspeed, controller=controller, source=source)  # fmt: skip


def parse_model_text(text: str, *, source: str = "") -> ModelFile:
    """Parse and validate a model file's TOML text (``source`` names it in errors)."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # Python 3.10
        import tomli as tomllib
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _err(source or "model file", f"not valid TOML: {exc}") from None
    try:
        return parse_model(table, source=source)
    except ModelFileError as exc:
        if source:
            raise ModelFileError(exc.option, f"{exc} (in {source})") from None
        raise


def _fmt(x: float) -> str:
    return repr(float(x))


def dump_model(mf: ModelFile, *, comment: str = "") -> str:
    """The TOML text of ``mf`` (transfer function or state space), which :func:`parse_model_text` reads
    back equal. ``comment`` lines go at the top, each prefixed with ``#``."""
    lines = [f"# {c}" if c else "#" for c in comment.splitlines()]
    lines.append(f"name = {_q(mf.name)}")
    if mf.description:
        lines.append(f"description = {_q(mf.description)}")
    if mf.allow_unstable:
        lines.append("allow_unstable = true")
    if mf.airspeed_m_s is not None:
        lines.append(f"airspeed_m_s = {_fmt(mf.airspeed_m_s)}  # the airspeed the model holds at")
    if mf.controller is not None:
        lines.append(f"controller = {_q(mf.controller)}  # the companion's default kind for this model")
    m = mf.model
    if isinstance(m, TransferFunctionModel):
        lines += [
            "",
            "# aileron [deg] -> roll angle [deg], descending powers of s",
            "[transfer_function]",
            "num = [" + ", ".join(_fmt(x) for x in m.num) + "]",
            "den = [" + ", ".join(_fmt(x) for x in m.den) + "]",
        ]
    else:
        def mat(rows: tuple[tuple[float, ...], ...]) -> str:
            return "[\n" + "".join("    [" + ", ".join(_fmt(x) for x in r) + "],\n" for r in rows) + "]"

        def strs(v: tuple[str, ...]) -> str:
            return "[" + ", ".join(_q(s) for s in v) + "]"

        lines += ["", "[state_space]", f"states = {strs(m.states)}", f"inputs = {strs(m.inputs)}",
                  f"input_units = {strs(m.input_units)}", f"outputs = {strs(m.outputs)}",
                  f"output_units = {strs(m.output_units)}", f"aileron = {_q(m.aileron)}",
                  f"roll = {_q(m.roll)}"]  # fmt: skip
        for k in ("roll_rate", "yaw", "yaw_rate"):
            if getattr(m, k) is not None:
                lines.append(f"{k} = {_q(getattr(m, k))}")
        lines += [f"A = {mat(m.A)}", f"B = {mat(m.B)}", f"C = {mat(m.C)}", f"D = {mat(m.D)}"]
    a = mf.actuator
    lines += [
        "",
        "# aileron actuator: first-order lag [s], rate limit [deg/s], deflection limit [deg]",
        "[actuator]",
        f"lag_s = {_fmt(a.lag_s)}",
        f"rate_deg_s = {_fmt(a.rate_deg_s)}",
        f"limit_deg = {_fmt(a.limit_deg)}",
    ]
    return "\n".join(lines) + "\n"


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def is_model_path(text: str) -> bool:
    """Whether a ``--model`` value names a file (ends in ``.toml`` or contains a path separator)
    rather than a built-in name or a ``jsbsim:`` aircraft."""
    return text.endswith(".toml") or "/" in text or "\\" in text
