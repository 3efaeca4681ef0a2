"""The cell as an environment: reset / observe / step(primitive), for sim and real alike.

Everything the policy, the viewer, calibration and real mode do to the cell goes through here: the
robot and the camera are the two interfaces of twin.interfaces, so the same loop drives the MuJoCo
twin (world = the SimWorld) and the real cell (world = None). Rewards and episode ends follow the
paper and VPG (method-and-baselines.md):
- grasp success: after closing and lifting, the jaws stopped short of fully closed (gap above
  GRASP_SUCCESS_GAP); reward 1. A successful grasp is carried to the bin and released.
- push success: the depth heightmap changed (more than the push-change threshold of pixels by more
  than 1 cm); reward 0.5.
- a primitive the planner refuses (unreachable, unsafe) is a failed action with the reason recorded;
  the arm does not move.
- a grasp never descends so far that an open jaw would land on something the camera sees
  (grasp_floor): the plate stops above it and the jaws close higher, as a careful real cell would.
- the episode ends when the workspace is empty (completed), after MAX_CONSECUTIVE_FAILURES failed
  actions in a row, or when an object left the workspace (incomplete).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.config import CellConfig
from twin.errors import SafetyError, UnreachableError
from twin.interfaces import Camera, Robot
from twin.motion import (
    DEFAULT_PARAMS,
    GripperSegment,
    MotionParams,
    MotionPlan,
    MotionPlanner,
    MoveSegment,
    bin_drop_spots,
)
from twin.perception import base_to_pixel, changed_pixels, make_heightmaps, push_change_threshold
from twin.perception.jaws import jaw_landing_height, tcp_floor_height
from twin.safety import SafetyLimits
from twin.types import Heightmaps, Outcome, Primitive, RGBDFrame

GRASP_SUCCESS_GAP = 0.002  # m: fully closed is 1 mm; anything held keeps the jaws wider than this
GRASP_REWARD = 1.0
PUSH_REWARD = 0.5
MAX_CONSECUTIVE_FAILURES = 10
PARK_TOLERANCE = 0.01  # rad: closer than this to the park pose counts as parked

DONE_EMPTY = "workspace empty"
DONE_FAILURES = f"{MAX_CONSECUTIVE_FAILURES} consecutive failed actions"
DONE_LEFT = "an object left the workspace"


@dataclass
class Observation:
    frame: RGBDFrame
    heightmaps: Heightmaps
    camera_pose: np.ndarray  # 4x4 camera optical frame -> Base


@dataclass
class StepResult:
    outcome: Outcome
    observation: Observation
    done: bool
    done_reason: str = ""

    @property
    def completed(self) -> bool:
        """The episode ended with every object removed."""
        return self.done and self.done_reason == DONE_EMPTY


class CellEnv:
    """One cell (robot + camera + config); `world` is the SimWorld in sim, None on the real cell."""

    def __init__(
        self,
        robot: Robot,
        camera: Camera,
        config: CellConfig,
        kinematics: Any,
        world: Any = None,
        params: MotionParams = DEFAULT_PARAMS,
        camera_pose: np.ndarray | None = None,
        preview: Callable[[MotionPlan, Heightmaps], None] | None = None,
        camera_for_seed: Callable[[int], Camera] | None = None,
    ) -> None:
        self.robot = robot
        # sim: a fresh camera (depth-noise generator) per episode seed, so that an episode depends
        # only on (scenario, seed, actions) and can be replayed alone
        self.camera_for_seed = camera_for_seed
        self.preview = preview  # real mode: the twin preview; raises SafetyError to refuse a plan
        self.camera = camera
        self.config = config
        self.world = world
        self.limits = SafetyLimits.from_config(config, kinematics)
        self.planner = MotionPlanner(kinematics, self.limits, config, params)
        self._camera_pose = camera_pose
        self.park_q = np.radians(np.asarray(config.robot.park_deg, dtype=float))
        self.drop_spots = bin_drop_spots(config)
        self.n_objects = 0
        self.grasped = 0  # successful grasps this episode (picks the next drop spot in the bin)
        self.consecutive_failures = 0
        self.last_observation: Observation | None = None
        self._rng = np.random.default_rng(0)

    @property
    def camera_pose(self) -> np.ndarray:
        """The calibration's pose if one was given, else the twin's true pose, else the config's."""
        if self._camera_pose is not None:
            return self._camera_pose
        if self.world is not None:
            return self.world.camera_pose
        return self.config.camera.pose

    # -- episode ------------------------------------------------------------------------------------

    def reset(self, scenario: Any = None, seed: int = 0) -> Observation:
        """Sim: build the scenario's scene from `seed`; real: the table as it is. Then observe."""
        self._rng = np.random.default_rng([seed, 0x7E5])  # perturbations: independent of the scene
        self.consecutive_failures = 0
        self.grasped = 0
        if self.camera_for_seed is not None:
            close = getattr(self.camera, "close", None)
            if close is not None:
                close()
            self.camera = self.camera_for_seed(seed)
        if self.world is not None:
            self.world.reset(scenario, seed)
            self.robot.gripper_open()
        observation = self.observe()
        if self.world is not None:
            self.n_objects = len(self.world.objects_in_workspace())
        else:
            from twin.perception import object_centres

            self.n_objects = len(object_centres(observation.heightmaps.depth, observation.heightmaps.color))
        return observation

    def observe(self) -> Observation:
        """Park the arm out of the camera's view, then read a frame and make the heightmaps."""
        self.park()
        frame = self.camera.read()
        ws = self.config.workspace
        heightmaps = make_heightmaps(frame, self.camera_pose, ws.bounds, ws.heightmap_size)
        self.last_observation = Observation(frame, heightmaps, self.camera_pose)
        return self.last_observation

    def park(self) -> None:
        """Move to the configured park pose (a safe joint-space move) unless already there."""
        q_now = self.robot.joint_positions()
        if np.max(np.abs(q_now - self.park_q)) > PARK_TOLERANCE:
            plan = self.planner.plan_joint_move(q_now, self.park_q, name="park")
            if self.preview is not None and self.last_observation is not None:
                self.preview(plan, self.last_observation.heightmaps)
            self.execute(plan)

    # -- actions ------------------------------------------------------------------------------------

    def step(self, primitive: Primitive) -> StepResult:
        """Plan, execute and judge one primitive; then perturb (dynamic scenarios) and observe."""
        before = self.last_observation if self.last_observation is not None else self.observe()
        started_sim, started_wall = self._sim_time(), time.perf_counter()
        x, y, z = primitive.position
        try:
            if primitive.kind == "grasp":
                drop = self.drop_spots[self.grasped % len(self.drop_spots)]
                plan = self.planner.plan_grasp(x, y, z, primitive.angle, self.robot.joint_positions(), drop,
                                               floor_z=self.grasp_floor(primitive, before.heightmaps))
            elif primitive.kind == "push":
                plan = self.planner.plan_push(x, y, z, primitive.angle, self.robot.joint_positions())
            else:
                raise UnreachableError(f"unknown primitive kind {primitive.kind!r}; expected push or grasp")
            if self.preview is not None:
                self.preview(plan, before.heightmaps)
        except (UnreachableError, SafetyError) as error:
            outcome = Outcome(primitive, success=False, reward=0.0, refused=True, reason=str(error))
            return self._finish(outcome, before, moved=False)
        planned_wall = time.perf_counter()
        execute = self._grasp if primitive.kind == "grasp" else self._push
        outcome = execute(primitive, plan)
        outcome.info["plan_s"] = plan.duration
        outcome.info["plan_wall_s"] = planned_wall - started_wall
        outcome.info["execute_wall_s"] = time.perf_counter() - planned_wall
        outcome.sim_time = self._sim_time() - started_sim
        return self._finish(outcome, before, moved=True)

    def grasp_floor(self, primitive: Primitive, heightmaps: Heightmaps) -> float | None:
        """Lowest tcp z (Base frame) for this grasp: the open jaw tips stop a clearance above
        the highest surface the camera sees under either plate, never pressing into an object.
        None off the heightmap (the planner refuses grasps outside the workspace)."""
        x, y, _ = primitive.position
        if primitive.pixel is not None:
            row, col = primitive.pixel
        elif heightmaps.workspace.contains_xy(x, y):
            row, col = base_to_pixel(x, y, heightmaps.workspace, heightmaps.depth.shape[0])
        else:
            return None
        landing = jaw_landing_height(heightmaps.depth, (row, col), primitive.angle, heightmaps.resolution)
        return self.config.workspace.table_z + float(tcp_floor_height(landing))

    def _grasp(self, primitive: Primitive, plan: MotionPlan) -> Outcome:
        lift = plan.index("lift")
        self.execute(plan, stop=lift + 1)
        width = self.robot.gripper_width()
        success = width > GRASP_SUCCESS_GAP
        if success:
            self.execute(plan, start=lift + 1)
            self.grasped += 1
        else:
            self.robot.gripper_open()
        return Outcome(primitive, success=success, reward=GRASP_REWARD if success else 0.0,
                       gripper_width=width, info={"yaw": plan.info["yaw"]})

    def _push(self, primitive: Primitive, plan: MotionPlan) -> Outcome:
        self.execute(plan)
        return Outcome(primitive, success=False, reward=0.0,
                       info={"yaw": plan.info["yaw"], "push_length": plan.info["push_length"]})

    def _finish(self, outcome: Outcome, before: Observation, moved: bool) -> StepResult:
        if moved and self.world is not None:
            outcome.info["perturbed"] = self.world.perturb(self._rng)
        after = self.observe() if moved else before
        if outcome.primitive.kind == "push" and not outcome.refused:
            changed = changed_pixels(before.heightmaps.depth, after.heightmaps.depth)
            outcome.changed_pixels = changed
            outcome.success = changed > push_change_threshold(after.heightmaps.resolution)
            outcome.reward = PUSH_REWARD if outcome.success else 0.0
        self.consecutive_failures = 0 if outcome.success else self.consecutive_failures + 1
        done, reason = self._episode_end(after)
        return StepResult(outcome, after, done, reason)

    def _episode_end(self, observation: Observation) -> tuple[bool, str]:
        if self.world is not None:
            if self.world.objects_out_of_bounds():
                return True, DONE_LEFT
            if not self.world.objects_in_workspace():
                return True, DONE_EMPTY
        else:
            from twin.perception import workspace_is_empty

            if workspace_is_empty(observation.heightmaps.depth):
                return True, DONE_EMPTY
        if self.consecutive_failures >= MAX_CONSECUTIVE_FAILURES:
            return True, DONE_FAILURES
        return False, ""

    # -- execution ----------------------------------------------------------------------------------

    def execute(self, plan: MotionPlan, start: int = 0, stop: int | None = None) -> None:
        """Run plan.segments[start:stop] on the robot, in order."""
        for segment in plan.segments[start:stop]:
            if isinstance(segment, MoveSegment):
                self.robot.follow_trajectory(segment.times, segment.q)
            elif isinstance(segment, GripperSegment) and segment.action == "close":
                self.robot.gripper_close(segment.force)
            else:
                self.robot.gripper_open()

    def _sim_time(self) -> float:
        return float(self.world.data.time) if self.world is not None else time.perf_counter()
