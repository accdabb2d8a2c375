"""The plant seam: the :class:`Plant` protocol every dynamics model meets, and :func:`make_plant`.

The autopilot (:mod:`plantsim.autopilot`) flies whatever :func:`make_plant` returns for its
configuration: a :class:`~plantsim.dynamics.Simulation` of a linear model, or a
:class:`~plantsim.jsbsim_plant.JsbsimPlant` for a JSBSim aircraft. Both import only
:mod:`plantsim.dynamics`'s shared types, never each other; this module is the one that knows
both. (The jsbsim package itself is an optional extra: :class:`JsbsimPlant` imports it when
one is made, and this module imports :mod:`plantsim.jsbsim_plant` only for a JSBSim aircraft.)
"""

from __future__ import annotations

from typing import Protocol

from plantsim.dynamics import Observation, Simulation, SimulationConfig
from plantsim.models import JsbsimAircraft, RollLoopGains

__all__ = ["Plant", "PlantModel", "make_plant"]


class PlantModel(Protocol):
    """What the autopilot reads of a plant's model: the gains of its own roll loop (FBWA)."""

    @property
    def roll_loop(self) -> RollLoopGains: ...


class Plant(Protocol):
    """A plant the autopilot can fly: surfaces in, an :class:`~plantsim.dynamics.Observation` out.

    ``internal_steps`` counts the integration steps taken since the last reset (benchmarks).
    """

    internal_steps: int

    @property
    def model(self) -> PlantModel: ...

    @property
    def observation(self) -> Observation:
        """The observation after the last :meth:`reset` or :meth:`step`."""
        ...

    @property
    def time_s(self) -> float: ...

    @property
    def aileron_full_scale_rad(self) -> float:
        """The aileron deflection at full stick [rad]."""
        ...

    @property
    def surfaces_rad(self) -> tuple[float, float]:
        """The surfaces' actual positions ``(aileron, rudder)`` [rad]."""
        ...

    def reset(self, seed: int | None = None) -> Observation: ...

    def step(self, aileron_cmd_rad: float, rudder_cmd_rad: float = 0.0, dt_s: float = 0.02) -> Observation:
        """Advance ``dt_s`` [s] with the surface commands [rad] held; return the new observation."""
        ...


def make_plant(config: SimulationConfig, *, seed: int | None = None) -> Plant:
    """The plant for ``config``: a :class:`~plantsim.dynamics.Simulation` of a linear model, or
    for a JSBSim aircraft a :class:`~plantsim.jsbsim_plant.JsbsimPlant`."""
    if isinstance(config.model, JsbsimAircraft):
        # imported here: a linear model's plant process never loads the JSBSim glue (about 13 ms)
        from plantsim.jsbsim_plant import JsbsimPlant

        return JsbsimPlant(config, seed=seed)
    return Simulation(config, seed=seed)
