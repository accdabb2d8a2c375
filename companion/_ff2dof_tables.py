"""The feed-forward tables of ``ff-2dof``, read from the package's data file ``ff2dof_tables.json``.

The file is generated, never edited: ``python -m tools design tables --write`` solves the LP of
:mod:`tools.design.feedforward` for each table and writes it, ``--check`` solves again and
compares (a test runs the check on every table). Here it is only read, once, at import, with
:mod:`importlib.resources` (so it is found in an installed package as in a checkout).

Each table: the aileron per unit reference step [rad/rad] held over :data:`TABLE_DT_S` from
``-preview_s`` on (the last value holds for ever after), and the LP's figures.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

__all__ = ["DATA_FILE", "TABLE_DT_S", "PLANT_NUM", "PLANT_DEN", "GP_NUM_PER_BETA", "TABLES", "load"]

DATA_FILE = "ff2dof_tables.json"
"""The data file's name inside the ``companion`` package."""


def load() -> dict[str, Any]:
    """The data file as written (plain JSON values)."""
    with resources.files("companion").joinpath(DATA_FILE).open(encoding="utf-8") as f:
        data: dict[str, Any] = json.load(f)
    return data


_DATA = load()

TABLE_DT_S: float = float(_DATA["table_dt_s"])
"""Hold period of every table [s]."""
PLANT_NUM: tuple[float, ...] = tuple(_DATA["plant_num"])
"""The model the tables are designed for (thesis-roll), aileron -> roll."""
PLANT_DEN: tuple[float, ...] = tuple(_DATA["plant_den"])
GP_NUM_PER_BETA: tuple[float, ...] = tuple(_DATA["gp_num_per_beta"])
"""pi-ffc's parallel compensator for beta = 1: ``Gp = Gmp - G``, over :data:`PLANT_DEN`."""
TABLES: dict[str, dict[str, Any]] = {
    key: {**{k: v for k, v in tab.items() if k != "u"}, "u": tuple(tab["u"])} for key, tab in _DATA["tables"].items()
}
"""Table name (``causal``, ``preview_<S>s``) -> its spec, its LP undershoot and ``u``."""
