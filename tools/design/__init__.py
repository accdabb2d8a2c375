"""The design toolkit: ``python -m tools design <step>`` over the control math in :mod:`companion.design`.

One module per step (``model``, ``pi``, ``ffc``, ``compensator``, ``robustness``, ``noise``,
``frontier``), each with ``run(options, progress) -> StepResult``; ``figures`` draws them,
``report`` formats them, ``cli`` is the command line.
"""

from ._result import Options, Row, StepResult
from .cli import STEPS, main, run_steps

__all__ = ["Options", "Row", "StepResult", "STEPS", "main", "run_steps"]
