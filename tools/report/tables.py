"""``python -m tools design tables --write | --check``: the ff-2dof tables the companion ships.

``--write`` solves every table's LP (:mod:`tools.design.feedforward`) and writes the package's
data file ``companion/ff2dof_tables.json``; ``--check`` solves again and compares the file with
the design within the solver's tolerances (:data:`~tools.design.feedforward.TABLE_U_TOL`),
exit status 1 with one line per difference. ``--table KEY`` does one table (repeatable).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import companion
from companion import _ff2dof_tables
from tools.design.feedforward import ALL_SPECS, compare_table, table_data, tables_data, tables_text

__all__ = ["DATA_PATH", "build_parser", "main"]

DATA_PATH = Path(companion.__file__).with_name(_ff2dof_tables.DATA_FILE)
"""The data file in the source tree (what ``--write`` writes)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools design tables",
                                description="Write or check the ff-2dof feed-forward tables (companion/ff2dof_tables.json).")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--write", action="store_true", help="solve every table and write the data file")
    what.add_argument("--check", action="store_true", help="solve again and compare with the data file")
    p.add_argument("--table", action="append", choices=[s.key for s in ALL_SPECS], default=None, metavar="KEY",
                   help=f"--check only these tables (repeatable; {', '.join(s.key for s in ALL_SPECS)}; default all)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        print(f"design tables: {msg}", file=sys.stderr, flush=True)

    if args.write:
        if args.table:
            print("design tables: error: --write writes every table (no --table)", file=sys.stderr)
            return 2
        DATA_PATH.write_text(tables_text(tables_data(progress=progress)), encoding="utf-8")
        progress(f"wrote {DATA_PATH} in {time.perf_counter() - t0:.1f} s")
        return 0
    shipped = json.loads(DATA_PATH.read_text(encoding="utf-8"))
    specs = [s for s in ALL_SPECS if args.table is None or s.key in args.table]
    bad = [f"{k}: in the file, not in the design" for k in shipped["tables"] if k not in {s.key for s in ALL_SPECS}]
    for spec in specs:
        progress(f"solving {spec.key}")
        if spec.key not in shipped["tables"]:
            bad.append(f"{spec.key}: not in the file")
            continue
        bad += compare_table(spec.key, shipped["tables"][spec.key], table_data(spec))
    fresh = tables_data(specs=())
    bad += [f"{k}: {shipped.get(k)!r} in the file, {v!r} in the design" for k, v in fresh.items()
            if k != "tables" and shipped.get(k) != v]
    for line in bad:
        print(line)
    progress(f"{len(specs)} table(s) checked in {time.perf_counter() - t0:.1f} s: "
             + ("the file is the design" if not bad else f"{len(bad)} difference(s); --write regenerates it"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
