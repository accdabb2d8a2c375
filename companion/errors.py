"""The companion's exception root: every error its own logic raises (bad input is ``protocol.errors.ConfigError``)."""

from __future__ import annotations

__all__ = ["CompanionError"]


class CompanionError(Exception):
    """Base of every error the companion's own logic raises; each also subclasses the builtin it is."""
