"""A campaign's specification (TOML): fixed settings, a ``[grid]`` product and optional Monte-Carlo draws.

::

    duration_s = 30            # fixed settings: every run gets these unless the grid varies them
    reference = "step"
    amplitude_deg = 30

    [grid]                     # lists; the runs are their product, in the order written
    controller = ["pi", "pi-ffc"]
    seed = [0, 1, 2]

    [monte_carlo]              # optional: `count` draws for every grid point
    count = 10
    sampler_seed = 1
    noise_deg = {dist = "uniform", low = 0.0, high = 0.2}
    params.kp = {dist = "normal", mean = 0.223, sd = 0.02}

Every run is one set of run keys (:data:`RUN_KEYS`). Draw ``i`` of the Monte-Carlo table is sampled
from a generator seeded with ``(sampler_seed, i)``, so it is the same for every grid point (each
controller meets the same sampled plants) and the same on any executor. Floats are kept to six
significant digits, as the flight processes' command lines carry them, so a row's parameters are
exactly what was flown. Unknown keys and bad values raise :class:`SpecError` naming the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.modelfile import is_model_path
from tools.errors import ToolError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "RUN_KEYS",
    "DEFAULTS",
    "DISTRIBUTIONS",
    "SpecError",
    "CampaignSpec",
    "load_spec",
    "parse_spec",
    "run_id",
    "plant_has_option",
]

REFERENCES = ("step", "ramp", "sine", "square", "complex")
MODELS = ("thesis-roll", "f16-lateral")


class SpecError(ToolError, ValueError):
    """A campaign spec is malformed; ``key`` names the offending entry (``grid.seed``...)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key


def _controllers() -> tuple[str, ...]:
    from companion.controller import ControllerKind

    return tuple(k.value for k in ControllerKind)


def _default_controller() -> str:
    """The companion's default controller kind (its registry's)."""
    from companion.registry import DEFAULT_KIND

    return DEFAULT_KIND.value


def plant_has_option(option: str) -> bool:
    """Whether this build's ``plantsim`` accepts ``option`` (e.g. ``--gain-scale``)."""
    from plantsim.cli import build_parser

    return option in build_parser()._option_string_actions


def _num(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise SpecError(key, f"must be a finite number, got {v!r}")
    return float(f"{float(v):g}")  # six significant digits: what the command line carries


def _check(pred: Callable[[float], bool], limit: str) -> Callable[[str, Any], float]:
    def check(key: str, v: Any) -> float:
        x = _num(key, v)
        if not pred(x):
            raise SpecError(key, f"must be {limit}, got {x:g}")
        return x

    return check


def _choice(values: Callable[[], tuple[str, ...]]) -> Callable[[str, Any], str]:
    def check(key: str, v: Any) -> str:
        allowed = values()
        if not isinstance(v, str) or v not in allowed:
            raise SpecError(key, f"{v!r} is not one of {', '.join(allowed)}")
        return v

    return check


def _model(key: str, v: Any) -> str:
    """A built-in model, a ``.toml`` model file (read and checked now; a path relative to the
    directory the campaign runs in) or a JSBSim aircraft ``jsbsim:NAME[@KCAS,FT]``."""
    from plantsim.models import plant_model
    from protocol.errors import ConfigError

    if not isinstance(v, str):
        raise SpecError(key, f"must be a model name or file, got {v!r}")
    try:
        plant_model(v)
        if is_model_path(v):
            from companion.cli import _file_controller

            _file_controller(v)  # its controller key names a kind
    except ConfigError as exc:
        raise SpecError(key, str(exc).split(": ", 1)[-1]) from None
    return v


def _seed(key: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
        raise SpecError(key, f"must be an integer in [0, 2**63), got {v!r}")
    return int(v)


def _bool(key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise SpecError(key, f"must be true or false, got {v!r}")
    return v


def _params(key: str, v: Any) -> dict[str, float]:
    if not isinstance(v, dict):
        raise SpecError(key, f"must be a table of controller parameters (e.g. {{kp = 0.2}}), got {v!r}")
    return {str(k): _num(f"{key}.{k}", x) for k, x in sorted(v.items())}


# run key -> validator; the companion checks controller parameters (an impossible one fails that run)
_VALIDATORS: dict[str, Callable[[str, Any], Any]] = {
    "controller": _choice(_controllers),
    "model": _model,
    "reference": _choice(lambda: REFERENCES),
    "amplitude_deg": _check(lambda x: abs(x) <= 90.0, "within +-90 deg"),
    "duration_s": _check(lambda x: 0.0 < x <= 86400.0, "in (0, 86400] s"),
    "rate_hz": _check(lambda x: 1.0 <= x <= 1000.0, "within 1..1000 Hz (lockstep period 1 ms..1 s)"),
    "seed": _seed,
    "noise_deg": _check(lambda x: x >= 0.0, ">= 0 deg"),
    "disturbance": _bool,
    "gain_scale": _check(lambda x: x > 0.0, "> 0 (1 = the nominal plant)"),
    "params": _params,
    # the plant's link faults (plantsim --link-*), each direction, seeded by the run's seed
    "link_loss": _check(lambda x: 0.0 <= x <= 1.0, "a probability in [0, 1]"),
    "link_delay_ms": _check(lambda x: 0.0 <= x <= 10_000.0, "within 0..10000 ms"),
    "link_jitter_ms": _check(lambda x: 0.0 <= x <= 10_000.0, "within 0..10000 ms"),
    "link_duplicate": _check(lambda x: 0.0 <= x <= 1.0, "a probability in [0, 1]"),
    "link_corrupt": _check(lambda x: 0.0 <= x <= 1.0, "a probability in [0, 1]"),
    # an RC failsafe: the plant's receiver silent for rc_lost_s simulated seconds from rc_lost_at_s
    # (plantsim --rc-lost START:END; 0 s: none)
    "rc_lost_at_s": _check(lambda x: 0.0 <= x <= 86400.0, "within 0..86400 s"),
    "rc_lost_s": _check(lambda x: 0.0 <= x <= 86400.0, "within 0..86400 s (0: no failsafe)"),
}
# run keys added after campaigns were flown: in a run's id only when not at their default, so the
# runs of an older campaign keep their ids (and --resume keeps matching them)
_LATER_KEYS = ("link_loss", "link_delay_ms", "link_jitter_ms", "link_duplicate", "link_corrupt",
               "rc_lost_at_s", "rc_lost_s")
RUN_KEYS: tuple[str, ...] = tuple(_VALIDATORS)
"""The settings a run is made of, in the order of the results' columns."""

DEFAULTS: dict[str, Any] = {
    "controller": "pi-ffc",  # replaced by the companion's default kind when a spec is parsed
    "model": "thesis-roll",
    "reference": "step",
    "amplitude_deg": 30.0,
    "duration_s": 60.0,
    "rate_hz": 50.0,
    "seed": 0,
    "noise_deg": 0.0,
    "disturbance": False,
    "gain_scale": 1.0,
    "params": {},
    "link_loss": 0.0,
    "link_delay_ms": 0.0,
    "link_jitter_ms": 0.0,
    "link_duplicate": 0.0,
    "link_corrupt": 0.0,
    "rc_lost_at_s": 0.0,
    "rc_lost_s": 0.0,
}
_CAMPAIGN_KEYS = {"timeout_s": _check(lambda x: x > 0.0, "> 0 s")}
_NUMERIC_KEYS = ("amplitude_deg", "duration_s", "rate_hz", "noise_deg", "gain_scale", *_LATER_KEYS)

DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "sd"),
    "lognormal": ("mean", "sigma"),
    "integers": ("low", "high"),
    "choice": ("values",),
}
"""Monte-Carlo distributions and their fields (numpy ``Generator`` methods; ``integers``: high
exclusive; ``normal`` and ``lognormal`` may add ``low``/``high`` to clip)."""


@dataclass(frozen=True)
class _Dist:
    key: str
    kind: str
    args: dict[str, Any]

    def sample(self, rng: Any) -> Any:
        a = self.args
        if self.kind == "uniform":
            v = rng.uniform(a["low"], a["high"])
        elif self.kind == "normal":
            v = rng.normal(a["mean"], a["sd"])
        elif self.kind == "lognormal":
            v = rng.lognormal(a["mean"], a["sigma"])
        elif self.kind == "integers":
            return int(rng.integers(int(a["low"]), int(a["high"])))
        else:
            vals = a["values"]
            return vals[int(rng.integers(0, len(vals)))]
        if "low" in a and self.kind != "uniform":
            v = max(v, a["low"])
        if "high" in a and self.kind != "uniform":
            v = min(v, a["high"])
        return float(f"{v:g}")


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed spec: the fixed settings, the grid, the Monte-Carlo table."""

    fixed: dict[str, Any]
    grid: dict[str, list[Any]]
    mc_count: int = 0
    mc_seed: int = 0
    mc: tuple[_Dist, ...] = ()
    timeout_s: float = 120.0
    source: str = ""
    controller_given: bool = True  # False: a model file's runs fly the companion's default for a file
    _n: int = field(default=0, repr=False)

    def runs(self) -> list[dict[str, Any]]:
        """Every run's settings, in a fixed order: the grid's product (keys as written), then draws."""
        import numpy as np

        keys = list(self.grid)
        draws = range(self.mc_count) if self.mc_count else [None]
        out: list[dict[str, Any]] = []
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            for draw in draws:
                run = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.fixed.items()}
                run.update({k: (dict(v) if isinstance(v, dict) else v) for k, v in zip(keys, combo, strict=True)})
                if draw is not None:
                    rng = np.random.default_rng([self.mc_seed, draw])
                    for d in self.mc:  # sorted by key: each key's draw is independent of the others' order
                        if d.key.startswith("params."):
                            run["params"] = dict(run["params"], **{d.key[7:]: d.sample(rng)})
                        else:
                            x = d.sample(rng)
                            run[d.key] = _VALIDATORS[d.key](f"monte_carlo.{d.key} (draw {draw})", x)
                    run["draw"] = draw
                run["params"] = dict(sorted(run["params"].items()))
                if not self.controller_given and is_model_path(str(run["model"])):
                    # a model file flies what the companion flies on one without --controller (its
                    # controller key, else the default for files)
                    from companion.cli import _controller
                    from companion.registry import kind_name

                    run["controller"] = kind_name(_controller(None, str(run["model"])))
                out.append(run)
        return out


def run_id(run: dict[str, Any]) -> str:
    """A run's key: a hash of its settings (what ``--resume`` matches on), 12 hex digits."""
    keys = [k for k in (*RUN_KEYS, "draw") if k not in _LATER_KEYS or run.get(k, DEFAULTS[k]) != DEFAULTS[k]]
    canon = json.dumps({k: run.get(k) for k in keys}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canon.encode()).hexdigest()[:12]


def _dist(key: str, v: Any) -> _Dist:
    name = f"monte_carlo.{key}"
    if not isinstance(v, dict) or "dist" not in v:
        raise SpecError(name, f"must be a distribution table such as {{dist = \"uniform\", low = 0.8, high = 1.2}}, got {v!r}")
    kind = v["dist"]
    if kind not in DISTRIBUTIONS:
        raise SpecError(f"{name}.dist", f"{kind!r} is not one of {', '.join(DISTRIBUTIONS)}")
    need = DISTRIBUTIONS[kind]
    allowed = set(need) | ({"low", "high"} if kind in ("normal", "lognormal") else set())
    for k in v:
        if k != "dist" and k not in allowed:
            raise SpecError(f"{name}.{k}", f"unknown field for {kind}; fields: {', '.join(need)}")
    for k in need:
        if k not in v:
            raise SpecError(f"{name}.{k}", f"missing (a {kind} distribution needs {', '.join(need)})")
    args = {k: x for k, x in v.items() if k != "dist"}
    if kind == "choice":
        if not isinstance(args["values"], list) or not args["values"]:
            raise SpecError(f"{name}.values", "must be a non-empty list")
    else:
        args = {k: _num(f"{name}.{k}", x) for k, x in args.items()}
    if kind in ("uniform", "integers") and not args["low"] < args["high"]:
        raise SpecError(f"{name}.high", f"must be above low ({args['low']:g}), got {args['high']:g}")
    if kind == "normal" and args["sd"] < 0 or kind == "lognormal" and args["sigma"] < 0:
        raise SpecError(f"{name}.{need[1]}", "must be >= 0")
    return _Dist(key, kind, args)


def _validate_sample(d: _Dist) -> None:
    """Check a distribution's values against its key's validator (bounds of uniform, choices...)."""
    base = "params" if d.key.startswith("params.") else d.key
    if d.kind == "choice":
        for i, x in enumerate(d.args["values"]):
            (_num if base == "params" else _VALIDATORS[base])(f"monte_carlo.{d.key}.values[{i}]", x)
    elif d.kind in ("uniform", "integers") and base != "params":
        for k in ("low", "high"):
            x = d.args[k]
            _VALIDATORS[base](f"monte_carlo.{d.key}.{k}", int(x) if base == "seed" else x)


def parse_spec(doc: dict[str, Any], source: str = "") -> CampaignSpec:
    """Validate a spec's TOML document (as :func:`tomllib.loads` returns it)."""
    fixed = dict(DEFAULTS, controller=_default_controller())
    timeout_s = 120.0
    grid: dict[str, list[Any]] = {}
    mc: dict[str, Any] = {}
    for key, v in doc.items():
        if key == "grid":
            if not isinstance(v, dict):
                raise SpecError("grid", "must be a table: [grid]")
            grid = v
        elif key == "monte_carlo":
            if not isinstance(v, dict):
                raise SpecError("monte_carlo", "must be a table: [monte_carlo]")
            mc = v
        elif key in _CAMPAIGN_KEYS:
            timeout_s = _CAMPAIGN_KEYS[key](key, v)
        elif key in _VALIDATORS:
            fixed[key] = _VALIDATORS[key](key, v)
        else:
            raise SpecError(key, f"unknown setting; known: {', '.join((*RUN_KEYS, *_CAMPAIGN_KEYS, 'grid', 'monte_carlo'))}")
    checked_grid: dict[str, list[Any]] = {}
    for key, values in grid.items():
        name = f"grid.{key}"
        if key not in _VALIDATORS:
            raise SpecError(name, f"unknown run key; known: {', '.join(RUN_KEYS)}")
        if not isinstance(values, list) or not values:
            raise SpecError(name, f"must be a non-empty list, got {values!r}")
        checked = [_VALIDATORS[key](f"{name}[{i}]", x) for i, x in enumerate(values)]
        if len({json.dumps(c, sort_keys=True) for c in checked}) != len(checked):
            raise SpecError(name, "has repeated values (each run would be flown twice)")
        checked_grid[key] = checked
    count, mc_seed, dists = 0, 0, []
    if mc:
        for key, v in mc.items():
            name = f"monte_carlo.{key}"
            if key == "count":
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise SpecError(name, f"must be an integer >= 1, got {v!r}")
                count = v
            elif key == "sampler_seed":
                mc_seed = _seed(name, v)
            elif key == "params":
                if not isinstance(v, dict):
                    raise SpecError(name, "must be a table of parameter distributions")
                dists += [_dist(f"params.{p}", d) for p, d in v.items()]
            elif key in _NUMERIC_KEYS or key in ("seed", "controller", "model", "reference"):
                dists.append(_dist(key, v))
            else:
                raise SpecError(name, f"not a sampled key; sampled: count, sampler_seed, params.NAME, "
                                      f"{', '.join((*_NUMERIC_KEYS, 'seed', 'controller', 'model', 'reference'))}")
        if "count" not in mc:
            raise SpecError("monte_carlo.count", "missing (how many draws per grid point)")
        for d in dists:
            _validate_sample(d)
            if d.key in checked_grid:
                raise SpecError(f"monte_carlo.{d.key}", "is also in [grid]: vary it in one place")
    varied = set(checked_grid) | {d.key for d in dists}
    gs_used = "gain_scale" in varied or fixed["gain_scale"] != 1.0
    if gs_used and not plant_has_option("--gain-scale"):
        raise SpecError("gain_scale", "this build's plantsim has no --gain-scale option")
    dists.sort(key=lambda d: d.key)
    given = "controller" in doc or "controller" in varied
    return CampaignSpec(fixed=fixed, grid=checked_grid, mc_count=count, mc_seed=mc_seed, mc=tuple(dists),
                        timeout_s=timeout_s, source=source, controller_given=given)


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a spec file; SpecError (key ``spec``) for unreadable or non-TOML files."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise SpecError("spec", f"cannot read {str(p)!r}: {exc.strerror}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("spec", f"{p.name} is not valid TOML: {exc}") from None
    return parse_spec(doc, source=str(p))
