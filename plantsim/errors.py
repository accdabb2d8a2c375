"""The plant's exception root: every error the simulation and its autopilot raise (bad input is
``protocol.errors.ConfigError``)."""

from __future__ import annotations

__all__ = ["PlantError", "StepError"]


class PlantError(Exception):
    """Base of every error the plant's own logic raises; each also subclasses the builtin it is."""


class StepError(PlantError, ValueError):
    """A simulation step asked for what it cannot do (a non-finite command, a bad time step), or one that failed."""
