"""The simulated cell as a CellEnv: the one way `twin run`, `twin train` and the benchmarks build it."""

from __future__ import annotations

from collections.abc import Callable

from twin.config import CellConfig
from twin.env import CellEnv
from twin.kinematics import Kinematics
from twin.sim.arm import SimArm
from twin.sim.camera import SimCamera
from twin.sim.world import SimWorld


def sim_cell_env(config: CellConfig, seed: int, arm_for: Callable[[SimWorld], SimArm] = SimArm,
                 camera_noise: bool = True) -> CellEnv:
    """A SimWorld seeded with `seed`, the arm `arm_for` puts on it, and its camera, whose noise is
    reseeded from every episode's seed (so an episode is a pure function of scenario, seed and
    actions: `twin train --resume` replays them, a benchmark steps two identical cells)."""
    world = SimWorld(config, seed=seed)

    def camera_for_seed(episode_seed: int) -> SimCamera:
        return SimCamera(world, noise=camera_noise, seed=episode_seed)

    return CellEnv(arm_for(world), camera_for_seed(seed), config, Kinematics(config.robot.tcp_offset), world,
                   camera_for_seed=camera_for_seed)
