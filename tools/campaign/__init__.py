"""Campaigns: many real SITL flights from one TOML spec, on a local process pool or a Dask cluster."""

from tools.campaign.flight import ROW_COLUMNS, WALL_CLOCK_COLUMNS, Launcher, fly_run
from tools.campaign.spec import RUN_KEYS, CampaignSpec, SpecError, load_spec, parse_spec, run_id

__all__ = [
    "CampaignSpec",
    "Launcher",
    "ROW_COLUMNS",
    "RUN_KEYS",
    "SpecError",
    "WALL_CLOCK_COLUMNS",
    "fly_run",
    "load_spec",
    "parse_spec",
    "run_id",
]
