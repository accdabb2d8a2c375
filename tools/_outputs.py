"""The one rule for a tool's output files: an existing file is never replaced without ``--overwrite``."""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable

__all__ = ["OVERWRITE_HELP", "add_overwrite", "refusal"]

OVERWRITE_HELP = "replace an existing output file (without it an existing one is refused, exit 2)"


def add_overwrite(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` the ``--overwrite`` flag every writing command shares."""
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)


def refusal(option: str, paths: Iterable[str | os.PathLike[str]], overwrite: bool) -> str | None:
    """The error for the first of ``paths`` that exists, or None when writing them replaces nothing.

    A directory where a file is to go is refused even with ``overwrite`` (it is not a file to replace).
    ``option`` names the argument that chose the path (``--out``, ``OUT.tlog``).
    """
    for p in paths:
        path = os.fspath(p)
        if os.path.isdir(path):
            return f"{option}: {path!r} is a directory, not a file"
        if os.path.lexists(path) and not overwrite:
            return f"{option}: {path!r} already exists; choose another name or add --overwrite"
    return None
