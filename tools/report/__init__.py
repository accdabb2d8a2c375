"""The design report: ``python -m tools design <step>`` (``rollpilot-design``) over the control math
in :mod:`companion.design`.

This package computes nothing of its own design: it runs the design layer's functions, sets their
figures beside the thesis's and formats them. One module per step, ``step_<name>.py`` (``model``,
``pi``, ``ffc``, ``compensator``, ``robustness``, ``noise``, ``frontier``, ``limit``), each with
``run(options, progress) -> StepResult``; ``plantfile`` runs the steps that apply to any model on a
model file; ``figures`` draws them, ``text`` formats them (terminal tables, Markdown), ``cli`` is
the command line. The step modules are named apart from :mod:`companion.design`'s (``step_ffc``
reports :mod:`tools.design.ffc`), so neither shadows the other in an import or a search.
"""

from ._result import Options, Row, StepResult
from .cli import STEPS, main, run_steps

__all__ = ["Options", "Row", "StepResult", "STEPS", "main", "run_steps"]
