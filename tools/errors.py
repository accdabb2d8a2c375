"""The tools' exception root: every error an offline tool raises about its input or its run (bad
options are ``protocol.errors.ConfigError``)."""

from __future__ import annotations

__all__ = ["ToolError"]


class ToolError(Exception):
    """Base of every error the tools raise; each also subclasses the builtin it is."""
