"""``plantsim --gain-scale K``: the model's gain times K (a plant the controller's model does not match)."""

from __future__ import annotations

import pytest

from plantsim.cli import build_parser, config_from_args
from plantsim.dynamics import Simulation, SimulationConfig
from protocol.errors import ConfigError


def _roll_after(gain: float, steps: int = 500) -> float:
    sim = Simulation(SimulationConfig(gain_scale=gain), seed=0)
    sim.reset(seed=0)
    for _ in range(steps):
        obs = sim.step(0.01, 0.0, 0.02)
    return obs.roll_rad


def test_gain_scale_multiplies_the_response() -> None:
    # property: the plant is linear behind a linear (unsaturated) actuator, so the roll scales exactly
    assert _roll_after(1.1) == pytest.approx(1.1 * _roll_after(1.0), rel=1e-9)
    assert _roll_after(0.9) == pytest.approx(0.9 * _roll_after(1.0), rel=1e-9)


def test_option_and_validation() -> None:
    args = build_parser().parse_args(["--gain-scale", "0.9"])
    assert config_from_args(args).sim.gain_scale == 0.9
    assert config_from_args(build_parser().parse_args([])).sim.gain_scale == 1.0
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--gain-scale", "-1"])
    with pytest.raises(ConfigError, match="gain_scale"):
        SimulationConfig(gain_scale=float("nan"))
