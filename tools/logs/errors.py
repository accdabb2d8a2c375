"""The log tools' errors, one tree at the bottom of ``tools.logs`` (every module imports from here,
this module imports nothing of the package; its root is ``tools.errors.ToolError``).

Split as the house style splits errors: what the user asked for that cannot be done (a missing file,
a directory, a file that is no recording: :class:`LogInputError`) apart from a recording that is
damaged (:class:`DamagedFileError`, whose message says how to repair it). Both are ``ValueError``s.
"""

from __future__ import annotations

from tools.errors import ToolError

__all__ = ["LogError", "LogInputError", "DamagedFileError", "ChunkError"]


class LogError(ToolError, ValueError):
    """Base of every error the log tools raise about their input."""


class LogInputError(LogError):
    """The input is not something the log tools can read at all (missing, not MCAP, not a tlog)."""


class DamagedFileError(LogError):
    """The file has no valid summary/index (a writer that was killed) or a corrupt chunk: run ``tools recover``."""


class ChunkError(DamagedFileError):
    """A chunk the index points at is not there, is cut short, or does not decompress."""
