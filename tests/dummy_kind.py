"""``companion`` with one more controller kind registered: ``p-test``, a proportional controller.

Run as ``python tests/dummy_kind.py ARGS...``: registers the kind (one parameters record, one
registry entry, nothing else) and runs ``companion.cli.main(ARGS)``. The test of the registry
flies it (tests/test_registry.py).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from companion import cli, registry
from companion.design.models import RollModel
from protocol.errors import ConfigError


@dataclass(frozen=True)
class PTestParams:
    """``u = kp e``."""

    kp: float = 0.05

    def as_dict(self) -> dict[str, float]:
        return {"kp": self.kp}


def _check(p: PTestParams) -> None:
    if not p.kp > 0.0:
        raise ConfigError("kp", f"must be > 0, got {p.kp}")


def _closed_form(p: PTestParams, _model: RollModel) -> registry.ClosedForm:
    return registry.ClosedForm({"u": np.array([p.kp]), "p": np.array([p.kp])}, np.array([1.0]))


ENTRY = registry.ControllerEntry(
    kind="p-test",
    summary="a proportional controller registered by a test: u = kp e (kp 0.05).",
    params_type=PTestParams,
    defaults=lambda _model: PTestParams(),
    check=_check,
    closed_form=_closed_form,
    terms=("p",),
)


def main(argv: list[str]) -> int:
    registry.register(ENTRY)
    return cli.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
