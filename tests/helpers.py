"""Small helpers shared by several test modules (pytest puts this folder on sys.path)."""

import dataclasses

from twin.config import CellConfig, load_cell_config


def full_speed_config() -> CellConfig:
    """The shipped cell with the override cap lifted, so emulated test motions take a second, not five."""
    config = load_cell_config()
    return dataclasses.replace(config, safety=dataclasses.replace(config.safety, max_override_pct=100))
