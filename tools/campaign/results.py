"""A campaign's table: the journal written as flights finish, ``results.csv`` and ``results.parquet``.

``DIR/results.jsonl`` gets one line per finished flight, flushed at once, so a campaign that is
stopped loses no finished flight and ``--resume`` knows what is done (keyed by ``run_id``, the
hash of a run's settings). ``results.csv`` (and Parquet, through pyarrow, when it is installed)
are written from it in run order at the end.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, TextIO

from tools.campaign.flight import ROW_COLUMNS

__all__ = ["Journal", "write_csv", "write_parquet", "read_csv", "JOURNAL", "CSV", "PARQUET"]

JOURNAL = "results.jsonl"
CSV = "results.csv"
PARQUET = "results.parquet"


class Journal:
    """Append-only record of finished rows in ``out_dir``; the rows already there by ``run_id``."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / JOURNAL
        self.rows: dict[str, dict[str, Any]] = {}
        self.bad_lines = 0
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    row = json.loads(line)
                    self.rows[row["run_id"]] = row  # a later line (a re-flown run) wins
                except (ValueError, KeyError, TypeError):
                    self.bad_lines += 1  # a line cut short by a kill: that run is flown again
        self._f: TextIO | None = None

    def append(self, row: dict[str, Any]) -> None:
        if self._f is None:
            self._f = open(self.path, "a")
        self._f.write(json.dumps(row, default=str) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows[row["run_id"]] = row

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """Rows in the given order, columns :data:`~tools.campaign.flight.ROW_COLUMNS`; written atomically."""
    tmp = Path(str(path) + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(ROW_COLUMNS)
        for r in rows:
            w.writerow([_cell(r.get(k)) for k in ROW_COLUMNS])
    os.replace(tmp, path)
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a results.csv as strings (for tests and quick looks)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_parquet(rows: list[dict[str, Any]], path: Path) -> Path | None:
    """The same table as Parquet, or None when pyarrow is not installed."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    cols: dict[str, list[Any]] = {k: [r.get(k) for r in rows] for k in ROW_COLUMNS}
    arrays = {}
    for k, vals in cols.items():
        kinds = {type(v) for v in vals if v is not None}
        if kinds <= {int, float} and float in kinds:
            vals = [None if v is None else float(v) for v in vals]
        elif len(kinds) > 1:
            vals = [None if v is None else str(v) for v in vals]
        arrays[k] = pa.array(vals)
    pq.write_table(pa.table(arrays), path)
    return path
