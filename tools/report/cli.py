"""``python -m tools design <step>``: reproduce the thesis's design math, correct it, and go past it.

``python -m tools design tables --write | --check`` writes or checks the ff-2dof tables (:mod:`tools.report.tables`).

Each step prints a table (ours, the thesis's, the difference); ``--json`` prints the same as JSON;
``--out DIR`` also writes PNG figures and a Markdown report (``DIR/report.md``). Progress of the
long parts goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from tools._outputs import add_overwrite, refusal

from ._result import Options, Progress, StepResult, dumps

if TYPE_CHECKING:
    from protocol.modelfile import ModelFile

__all__ = ["STEPS", "build_parser", "run_steps", "main"]


def _step(module: str) -> Callable[[Options, Progress], StepResult]:
    def run(opts: Options, progress: Progress) -> StepResult:
        import importlib

        return importlib.import_module(f"tools.report.step_{module}").run(opts, progress)

    return run


STEPS: dict[str, tuple[Callable[[Options, Progress], StepResult], str]] = {
    "model": (_step("model"), "chapter 2: transfer functions from the state space, G(s), the open loop closed"),
    "pi": (_step("pi"), "chapter 3: PI step info and margins, eq. 4.2.1, our auto-tuner, P and PID"),
    "ffc": (_step("ffc"), "section 4.3-4.4: the FFC split, Table 4.4.1, the L sweep, the true roll"),
    "compensator": (_step("compensator"), "the zero-DC-gain compensator (pi-ffc) and every controller's true roll"),
    "robustness": (_step("robustness"), "section 4.5 done right: Monte-Carlo, vertices, worst case, margins"),
    "noise": (_step("noise"), "section 4.6: N(s) = 0.5/(s + 4)"),
    "frontier": (_step("frontier"), "the RHP-zero undershoot bound and the Pareto front of settling vs undershoot"),
    "limit": (_step("limit"), "the least undershoot any controller can reach per settling time (an LP), "
                              "every controller as 'N x the limit'"),
}
"""Step name -> (runner, one-line help), in the order ``all`` runs them."""


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    steps = "\n".join(f"  {k:<12} {h}" for k, (_f, h) in STEPS.items())
    p = argparse.ArgumentParser(
        prog="python -m tools design",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Reproduce, correct and extend the thesis's control design (chapters 2-4, Appendices A-B).",
        epilog=f"steps:\n{steps}\n  {'all':<12} every step above, in this order\n\n"
               "python -m tools design tables --write | --check: write or check the ff-2dof tables the companion ships",
    )
    p.add_argument("step", choices=[*STEPS, "all"], help="what to compute")
    p.add_argument("--json", action="store_true", help="print machine-readable results instead of tables")
    p.add_argument("--out", metavar="DIR", default=None, help="write PNG figures and DIR/report.md")
    add_overwrite(p)
    p.add_argument("--samples", type=int, default=10_000, metavar="N", help="Monte-Carlo samples per box (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--quick", action="store_true", help="smaller frontier search and fewer samples (a first look)")
    p.add_argument("--model", default="thesis-roll", metavar="MODEL",
                   help="the aircraft: thesis-roll (default: the thesis's G(s), every step beside the thesis's "
                   "numbers), f16-lateral, or a PATH.toml model file; on a model other than thesis-roll the "
                   "steps that apply to any model run (model, pi, limit; 'all' runs those) and report our "
                   "figures alone (limit: f16-lateral is minimum phase, no limit)")
    p.add_argument("--amplitude", type=float, default=30.0, metavar="DEG",
                   help="limit: the reference step (default 30 deg; the aileron limits scale with it)")
    p.add_argument("--preview", type=float, default=0.0, metavar="S",
                   help="limit: the aileron may start S seconds before the step (default 0: causal)")
    return p


def run_steps(names: list[str], opts: Options, progress: Progress, model: ModelFile | None = None) -> list[StepResult]:
    """Run the named steps in order (on ``model``, a :class:`~protocol.modelfile.ModelFile`, when
    given: see :mod:`tools.report.plantfile`)."""
    out = []
    for i, name in enumerate(names, 1):
        if len(names) > 1:
            progress(f"[{i}/{len(names)}] {name}")
        if model is not None and name in ("model", "pi"):
            from . import plantfile

            run = plantfile.run_model if name == "model" else plantfile.run_pi
            out.append(run(model, opts, progress))
        else:
            out.append(STEPS[name][0](opts, progress))
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad arguments)."""
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["tables"]:
        from . import tables

        return tables.main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 100 <= args.samples <= 10_000_000:
        parser.error(f"--samples: must be within 100..10000000, got {args.samples}")
    if args.seed < 0:
        parser.error(f"--seed: must be >= 0, got {args.seed}")
    if args.out:
        out_dir = Path(args.out)
        if out_dir.exists() and not out_dir.is_dir():
            parser.error(f"--out {args.out}: is a file, not a directory")
        refused = refusal("--out", [out_dir / "report.md", out_dir / "results.json"], args.overwrite)
        if refused is not None:
            parser.error(f"{refused} (a previous report?)")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f"--out {args.out}: cannot create the directory ({exc.strerror})")
    if not (args.amplitude != 0.0 and abs(args.amplitude) <= 90.0):
        parser.error(f"--amplitude must be non-zero and within +-90 deg, got {args.amplitude:g}")
    if not 0.0 <= args.preview <= 60.0:
        parser.error(f"--preview must be within 0..60 s, got {args.preview:g}")
    samples = min(args.samples, 2000) if args.quick and args.samples == 10_000 else args.samples
    opts = Options(samples=samples, seed=args.seed, quick=args.quick, model=args.model,
                   amplitude_deg=args.amplitude, preview_s=args.preview)
    names = list(STEPS) if args.step == "all" else [args.step]
    model = None
    if args.model != "thesis-roll":
        from protocol.modelfile import ModelFileError

        from .plantfile import FILE_STEPS, load_model

        try:
            model = load_model(args.model)
        except (ModelFileError, OSError) as exc:
            parser.error(f"--model: {getattr(exc, 'strerror', None) or exc}" + (
                f" ({args.model})" if isinstance(exc, OSError) else ""))
        if args.step == "all":
            names = list(FILE_STEPS)
        elif args.step not in FILE_STEPS:
            parser.error(f"step {args.step!r} reproduces the thesis's FFC design, whose parameters and reference "
                         f"values belong to thesis-roll; on --model {args.model} the steps "
                         f"{' and '.join(FILE_STEPS)} apply")
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        print(f"design: {msg}", file=sys.stderr, flush=True)

    try:
        results = run_steps(names, opts, progress, model)
    except ValueError as exc:  # a model the design rules cannot control
        print(f"design: error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        from . import figures as figs
        from .text import markdown_report

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        written: dict[str, list[tuple[str, str]]] = {}
        for r in results:
            progress(f"figures for {r.step}")
            written[r.step] = figs.render(r, out)
        import control
        import matplotlib
        import numpy
        import scipy

        versions = {"numpy": numpy.__version__, "scipy": scipy.__version__, "control": control.__version__,
                    "matplotlib": matplotlib.__version__}
        cmd = "python -m tools design " + " ".join(argv if argv is not None else sys.argv[1:])
        (out / "report.md").write_text(markdown_report(results, written, command=cmd, quick=args.quick,
                                                       versions=versions))
        (out / "results.json").write_text(dumps(results) + "\n")
        progress(f"wrote {out / 'report.md'}, {out / 'results.json'} and {sum(len(v) for v in written.values())} figures")
    if args.json:
        print(dumps(results))
    else:
        from .text import format_text

        print("\n\n".join(format_text(r) for r in results))
    progress(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
