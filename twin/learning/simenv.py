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
        from twin.env import CellEnv
        from twin.kinematics import Kinematics
        from twin.sim.arm import SimArm
        from twin.sim.camera import SimCamera
        from twin.sim.world import SimWorld

        self.config = load_cell_config(cell)
        self.world = SimWorld(self.config, seed=seed)

        def camera_for_seed(episode_seed: int) -> SimCamera:
            return SimCamera(self.world, noise=camera_noise, seed=episode_seed)

        kinematics = Kinematics(self.config.robot.tcp_offset)
        self.env = CellEnv(SimArm(self.world), camera_for_seed(seed), self.config, kinematics,
                           world=self.world, camera_for_seed=camera_for_seed)

    def reset(self, scenario: Any, seed: int) -> Any:
        return self.env.reset(scenario, seed)

    def step(self, primitive: Primitive) -> Any:
        return self.env.step(primitive)

    @property
    def n_objects(self) -> int:
        return self.env.n_objects
