"""The simulated cell as the trainer's environment.

Each episode gets a fresh camera-noise generator seeded from the episode seed (CellEnv's
camera_for_seed), so an episode is a pure function of (scenario, seed, actions): that is what lets
`twin train --resume` rebuild the scene exactly by resetting and replaying the episode's primitives.
"""

from __future__ import annotations

import os
from typing import Any

from twin.types import Primitive


class SimTrainingEnv:
    """twin.env.CellEnv on a SimWorld, with per-episode camera-noise seeds."""

    def __init__(self, cell: str | None = None, seed: int = 0, camera_noise: bool = True) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from twin.config import load_cell_config
        from twin.sim.cell_env import sim_cell_env

        self.config = load_cell_config(cell)
        self.env = sim_cell_env(self.config, seed, camera_noise=camera_noise)
        self.world = self.env.world

    def reset(self, scenario: Any, seed: int) -> Any:
        return self.env.reset(scenario, seed)

    def step(self, primitive: Primitive) -> Any:
        return self.env.step(primitive)

    @property
    def n_objects(self) -> int:
        return self.env.n_objects
