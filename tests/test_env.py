"""CellEnv: episodes end as the method notes say, runs repeat bit for bit, observations are taken
with the arm parked, dynamic scenes move between actions, and the heuristic policy decides sensibly."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from test_primitives import make_env, write_scene  # noqa: E402

from twin.env import DONE_EMPTY, DONE_FAILURES, DONE_LEFT, MAX_CONSECUTIVE_FAILURES  # noqa: E402
from twin.perception import base_to_pixel, object_mask  # noqa: E402
from twin.policies import make_policy  # noqa: E402
from twin.scenarios import get_scenario  # noqa: E402
from twin.types import Primitive  # noqa: E402

OUT_OF_WORKSPACE = Primitive("grasp", (0.40, 0.42, -0.35), 0.0)  # refused: the arm never moves


@pytest.fixture(scope="module")
def cell():
    return make_env()


def _cube(x: float, y: float, yaw_deg: float = 0.0) -> dict:
    return {"shape": "cube", "size": [0.025] * 3, "pose": [x, y, yaw_deg]}


def test_ten_consecutive_failures_end_the_episode(cell, tmp_path):
    env, _ = cell
    env.reset(write_scene(tmp_path, [_cube(0.0, 0.42)]), 0)
    for attempt in range(1, MAX_CONSECUTIVE_FAILURES + 1):
        result = env.step(OUT_OF_WORKSPACE)
        assert result.done == (attempt == MAX_CONSECUTIVE_FAILURES)
    assert result.done_reason == DONE_FAILURES and not result.completed


def test_a_success_resets_the_failure_count(cell, tmp_path):
    env, world = cell
    env.reset(write_scene(tmp_path, [_cube(0.0, 0.42), _cube(0.1, 0.5)]), 0)
    for _ in range(MAX_CONSECUTIVE_FAILURES - 1):
        env.step(OUT_OF_WORKSPACE)
    centre = world.object_poses()["obj_00"][:3, 3]
    assert env.step(Primitive("grasp", (centre[0], centre[1], centre[2] + 0.0125), 0.0)).outcome.success
    assert env.consecutive_failures == 0
    assert not env.step(OUT_OF_WORKSPACE).done


def test_an_object_leaving_the_workspace_ends_the_episode_incomplete(cell, tmp_path):
    env, world = cell
    env.reset(write_scene(tmp_path, [_cube(0.0, 0.42), _cube(0.1, 0.5)]), 0)
    # the scene changes under the arm (a block falls off the table's edge): put one beyond it
    adr = world.object_qpos_adr["obj_01"]
    world.data.qpos[adr:adr + 3] = (0.0, 0.75, -0.3)
    mujoco.mj_forward(world.model, world.data)
    result = env.step(OUT_OF_WORKSPACE)
    assert result.done and result.done_reason == DONE_LEFT and not result.completed


def test_clearing_the_workspace_completes_the_episode(cell, tmp_path):
    env, world = cell
    env.reset(write_scene(tmp_path, [_cube(-0.05, 0.40)]), 0)
    assert env.n_objects == 1
    centre = world.object_poses()["obj_00"][:3, 3]
    result = env.step(Primitive("grasp", (centre[0], centre[1], centre[2] + 0.0125), 0.0))
    assert result.done and result.done_reason == DONE_EMPTY and result.completed


def test_observations_are_taken_with_the_arm_parked_and_show_the_objects(cell, tmp_path):
    env, world = cell
    env.reset(write_scene(tmp_path, [_cube(0.05, 0.45)]), 0)
    result = env.step(Primitive("push", (-0.1, 0.3, env.config.workspace.table_z), 0.0))  # far away
    np.testing.assert_allclose(env.robot.joint_positions(), env.park_q, atol=0.01)
    depth = result.observation.heightmaps.depth
    row, col = base_to_pixel(0.05, 0.45, env.config.workspace.bounds, depth.shape[0])
    assert depth[row, col] == pytest.approx(0.025, abs=0.003)
    assert object_mask(depth).sum() == pytest.approx((25 / 1.34) ** 2, rel=0.25)  # the cube only
    assert not result.outcome.success  # nothing moved: the push missed
    assert result.outcome.changed_pixels < 300


def _run(scenario: str, seed: int, actions: int) -> tuple[list, dict]:
    env, world = make_env(noise=True)
    policy = make_policy("heuristic")
    observation = env.reset(get_scenario(scenario), seed)
    outcomes = []
    for _ in range(actions):
        result = env.step(policy.decide(observation.heightmaps).primitive)
        outcomes.append((result.outcome.primitive, result.outcome.success, result.outcome.reward,
                         result.outcome.gripper_width, result.outcome.changed_pixels, result.done))
        observation = result.observation
        if result.done:
            break
    return outcomes, world.object_poses()


def test_same_seed_and_actions_give_the_same_outcome_bit_for_bit():
    first, poses_first = _run("dynamic-medium", 5, 3)
    second, poses_second = _run("dynamic-medium", 5, 3)
    assert first == second
    for name in poses_first:
        np.testing.assert_array_equal(poses_first[name], poses_second[name])


def test_dynamic_scenes_move_between_actions_and_static_ones_do_not(cell):
    env, _ = cell
    far_push = Primitive("push", (-0.14, 0.28, env.config.workspace.table_z), 0.0)
    env.reset(get_scenario("dynamic-hard"), 1)
    perturbed = [env.step(far_push).outcome.info["perturbed"] for _ in range(2)]
    assert any(perturbed)
    env.reset(get_scenario("static-hard"), 1)
    assert env.step(far_push).outcome.info["perturbed"] == []


def test_heuristic_grasps_an_isolated_cuboid_across_its_narrow_side(cell, tmp_path):
    env, _ = cell
    scene = [{"shape": "cuboid", "size": [0.045, 0.024, 0.024], "pose": [0.02, 0.44, 30.0]}]
    observation = env.reset(write_scene(tmp_path, scene), 0)
    decision = make_policy("heuristic").decide(observation.heightmaps)
    primitive = decision.primitive
    assert primitive.kind == "grasp"
    assert np.hypot(primitive.position[0] - 0.02, primitive.position[1] - 0.44) < 0.004
    # narrow side along the cuboid's y axis: 30 + 90 = 120 deg, nearest bins 112.5 / 292.5 deg
    assert primitive.rotation % 8 == 5
    assert decision.q_maps["grasp"].shape == (16, 224, 224)
    assert decision.masks["grasp"][primitive.pixel]
    assert env.step(primitive).outcome.success


def test_heuristic_pushes_when_touching_blocks_leave_no_room_for_the_jaws(cell, tmp_path):
    env, _ = cell
    scene = [_cube(x, y) for x in (-0.0126, 0.0126) for y in (0.4074, 0.4326)]  # a 2 x 2 block
    observation = env.reset(write_scene(tmp_path, scene), 0)
    decision = make_policy("heuristic").decide(observation.heightmaps)
    assert decision.primitive.kind == "push"
    assert decision.masks["push"][decision.primitive.pixel]  # starts in the push ring, not on a block
    result = env.step(decision.primitive)
    assert result.outcome.success  # the push moved something


class _RecordingRobot:
    """A Robot that goes wherever it is told at once and remembers what it was told."""

    def __init__(self, q: np.ndarray) -> None:
        self.q = np.array(q, dtype=float)
        self.calls: list[str] = []

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def follow_trajectory(self, times, positions) -> None:
        self.calls.append("move")
        self.q = np.array(positions[-1], dtype=float)

    def stop(self) -> None:
        self.calls.append("stop")

    def gripper_open(self) -> None:
        self.calls.append("open")

    def gripper_close(self, force: float = 1.0) -> float:
        self.calls.append("close")
        return 0.001

    def gripper_width(self) -> float:
        return 0.001


class _FlatTableCamera:
    """The D415 over an empty table: every pixel sees the table top, 0.60 m below the camera."""

    def __init__(self, config, robot: _RecordingRobot) -> None:
        self.intrinsics, self.robot = config.camera.intrinsics, robot

    def read(self):
        from twin.types import RGBDFrame

        self.robot.calls.append("read")
        shape = (self.intrinsics.height, self.intrinsics.width)
        return RGBDFrame(np.full((*shape, 3), 90, np.uint8), np.full(shape, 0.60, np.float32),
                         self.intrinsics, 0.0)


def test_real_mode_parks_before_each_frame_and_ends_on_an_empty_table():
    from twin.config import load_cell_config
    from twin.env import CellEnv
    from twin.kinematics import Kinematics

    config = load_cell_config()
    robot = _RecordingRobot(np.radians([0.0, 0.0, 0.0, 0.0, -90.0, 0.0]))  # home: in the camera's view
    env = CellEnv(robot, _FlatTableCamera(config, robot), config, Kinematics(config.robot.tcp_offset))
    env.reset(None, 0)
    assert robot.calls[:2] == ["move", "read"]  # parked first, then looked
    np.testing.assert_allclose(robot.q, env.park_q)
    assert env.n_objects == 0
    result = env.step(Primitive("grasp", (0.0, 0.42, config.workspace.table_z), 0.0))
    assert not result.outcome.success and result.outcome.gripper_width == 0.001
    assert result.done and result.done_reason == DONE_EMPTY
    assert robot.calls[-1] == "read" and robot.calls[-2] == "move"  # back to park before the frame
