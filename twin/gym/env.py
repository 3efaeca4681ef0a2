"""PushGraspEnv: the simulated cell (twin.env.CellEnv on a SimWorld) behind Gymnasium's API.

Spaces follow the paper (Zeng et al.'s VPG, as Huang et al. 2024 use it):
- observation: {"color": uint8 (H, W, 3), "depth": float32 (H, W), metres above the table}, the
  heightmaps the policies see (224 x 224 over the 30 cm workspace);
- action: MultiDiscrete([2, 16, H, W]) = (primitive 0 push / 1 grasp, rotation bin k, i.e. angle
  k * 22.5 degrees from +x towards +y, heightmap row, col); the primitive acts at that pixel's
  point, as the learned policy's would;
- reward: the outcome's, as CellEnv judges it (grasp 1, push that changed the scene 0.5, else 0).

Episode ends: `terminated` when the workspace is clear or an object left it (states of the task,
nothing more can happen in them); `truncated` after 10 failed actions in a row (VPG's reset rule)
and at the action limit of `twin run` / `twin eval` (3 per object + 10). Both are give-up bounds of
the loop, not states of the task: the scene is still there and the value of what follows is not
zero, so an agent should bootstrap through them, which is what Gymnasium's `truncated` means.

`reset(seed=N)` builds the same scene as `twin run --seed N`'s first episode; `reset()` draws the
seed from the env's generator, so a seeded reset followed by unseeded ones repeats exactly.
"""

from __future__ import annotations

import os
from typing import Any, get_args

import gymnasium
import numpy as np
from gymnasium import spaces

from twin.env import DONE_EMPTY, DONE_FAILURES, DONE_LEFT, StepResult
from twin.errors import ConfigError
from twin.learning.network import NUM_ROTATIONS
from twin.metrics import ACTION_LIMIT_REASON, action_limit
from twin.perception import pixel_to_base
from twin.types import Heightmaps, Primitive, PrimitiveKind

PRIMITIVES: tuple[PrimitiveKind, ...] = get_args(PrimitiveKind)  # action[0]: 0 push, 1 grasp
RENDER_MODES = ["rgb_array"]
Observation = dict[str, np.ndarray]


def primitive_from_action(action: np.ndarray, heightmaps: Heightmaps) -> Primitive:
    """The primitive an action names: at its pixel's point (table height plus the heightmap's),
    angle = rotation * 2 pi / NUM_ROTATIONS."""
    kind, rotation, row, col = (int(v) for v in action)
    return Primitive(PRIMITIVES[kind], pixel_to_base(row, col, heightmaps),
                     2 * np.pi * rotation / NUM_ROTATIONS, pixel=(row, col), rotation=rotation)


def action_from_primitive(primitive: Primitive) -> np.ndarray:
    """The action of a primitive a twin policy chose (it carries its pixel and rotation bin)."""
    if primitive.pixel is None or primitive.rotation is None:
        raise ValueError(f"primitive {primitive}: expected its heightmap pixel and rotation bin")
    return np.array([PRIMITIVES.index(primitive.kind), primitive.rotation, *primitive.pixel], dtype=np.int64)


class PushGraspEnv(gymnasium.Env):
    """Push and grasp on the simulated cell; `scenario` (a name of `twin scenarios`) is a make
    option and a reset option (`options={"scenario": ...}`, kept for later resets)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 1}  # one frame per action

    def __init__(self, scenario: str = "static-medium", render_mode: str | None = None,
                 cell: str | None = None, camera_noise: bool = True, max_actions: int | None = None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ConfigError(f"render_mode {render_mode!r}: expected None or one of {RENDER_MODES}")
        if max_actions is not None and max_actions < 1:
            raise ConfigError(f"max_actions {max_actions}: expected at least 1 (or None: 3 per object + 10)")
        os.environ.setdefault("MUJOCO_GL", "egl")
        from twin.config import load_cell_config
        from twin.scenarios import get_scenario
        from twin.sim.cell_env import sim_cell_env

        self._get_scenario = get_scenario
        self.scenario = get_scenario(scenario)
        self.render_mode = render_mode
        self.max_actions = max_actions
        config = load_cell_config(cell)
        self.workspace = config.workspace.bounds
        self.cell = sim_cell_env(config, 0, camera_noise=camera_noise)
        size = config.workspace.heightmap_size
        top = self.workspace.z_max - self.workspace.table_z  # make_heightmaps drops points above z_max
        self.observation_space = spaces.Dict({
            "color": spaces.Box(0, 255, (size, size, 3), np.uint8),
            "depth": spaces.Box(0.0, top, (size, size), np.float32),
        })
        self.action_space = spaces.MultiDiscrete([len(PRIMITIVES), NUM_ROTATIONS, size, size])
        self._actions = 0
        self._limit = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "scenario" in options:
            self.scenario = self._get_scenario(options["scenario"])
        episode_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        observation = self.cell.reset(self.scenario, episode_seed)
        self._actions = 0
        self._limit = self.max_actions or action_limit(self.cell.n_objects)
        info = {"scenario": self.scenario.name, "seed": episode_seed, "objects": self.cell.n_objects,
                "action_limit": self._limit}
        return self._observation(observation.heightmaps), info

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        if self.cell.last_observation is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        action = np.asarray(action)
        if not self.action_space.contains(action.astype(np.int64)):
            raise ValueError(f"action {action.tolist()}: expected [primitive 0..1 (push, grasp), "
                             f"rotation 0..{NUM_ROTATIONS - 1}, row, col] inside {self.action_space}")
        result = self.cell.step(primitive_from_action(action, self.cell.last_observation.heightmaps))
        self._actions += 1
        terminated = result.done_reason in (DONE_EMPTY, DONE_LEFT)
        truncated = not terminated and (result.done_reason == DONE_FAILURES or self._actions >= self._limit)
        reason = result.done_reason or (f"{ACTION_LIMIT_REASON} ({self._limit})" if truncated else "")
        return (self._observation(result.observation.heightmaps), float(result.outcome.reward),
                terminated, truncated, self._info(result, reason))

    def render(self) -> np.ndarray | None:
        """The camera's last colour image (H, W, 3) uint8, taken with the arm parked."""
        if self.render_mode != "rgb_array" or self.cell.last_observation is None:
            return None
        return self.cell.last_observation.frame.rgb.copy()

    def close(self) -> None:
        close = getattr(self.cell.camera, "close", None)
        if close is not None:
            close()

    @staticmethod
    def _observation(heightmaps: Heightmaps) -> Observation:
        # copies: a refused action returns the observation before it, and users keep what they get
        return {"color": np.array(heightmaps.color, dtype=np.uint8),
                "depth": np.array(heightmaps.depth, dtype=np.float32)}

    def _info(self, result: StepResult, done_reason: str) -> dict[str, Any]:
        """What the action did; only values that repeat for a seed and actions (no wall times)."""
        outcome = result.outcome
        return {"primitive": outcome.primitive.kind, "position": outcome.primitive.position,
                "angle": outcome.primitive.angle, "success": bool(outcome.success),
                "refused": bool(outcome.refused), "reason": outcome.reason, "done_reason": done_reason,
                "actions": self._actions, "objects_left": len(self.cell.world.objects_in_workspace()),
                "sim_time": outcome.sim_time}
