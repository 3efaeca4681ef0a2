"""Grasp and push primitives executed in physics: scripted grasps at object centres succeed and end
in the bin, an empty grasp fails, a push moves a cube 5 +- 1 cm, unreachable primitives are refused
before the arm moves."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from twin.config import load_cell_config  # noqa: E402
from twin.env import GRASP_REWARD, PUSH_REWARD, CellEnv  # noqa: E402
from twin.errors import SafetyError, UnreachableError  # noqa: E402
from twin.kinematics import Kinematics  # noqa: E402
from twin.motion import MotionPlanner, MoveSegment  # noqa: E402
from twin.safety import SafetyLimits  # noqa: E402
from twin.scenarios import Scenario  # noqa: E402
from twin.sim.arm import SimArm  # noqa: E402
from twin.sim.camera import SimCamera  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402
from twin.types import Primitive  # noqa: E402

ROTATIONS = 16
FITS = 0.029  # widest object extent across the jaws that leaves 2 mm per side of the 33 mm opening
SHAPES = {  # shape: (size, lying)
    "cube": ((0.025, 0.025, 0.025), False),
    "cuboid": ((0.045, 0.024, 0.024), False),
    "cylinder": ((0.025, 0.025, 0.040), False),
    "cylinder-lying": ((0.025, 0.025, 0.040), True),
    "prism": ((0.035, 0.024, 0.026), False),
    "arch": ((0.050, 0.024, 0.028), False),
}
POSITIONS = [(0.0, 0.42), (-0.11, 0.31), (0.11, 0.53), (0.11, 0.31), (-0.11, 0.53)]


def write_scene(directory: Path, objects: list[dict], name: str = "scene") -> Scenario:
    """A one-off arrangement file (twin.sim.arrangements format) and a scenario that loads it."""
    path = directory / f"{name}.json"
    path.write_text(json.dumps({"format": "twin-arrangement/1", "objects": objects}))
    return Scenario(name, "test scene", len(objects), arrangement=str(path))


def make_env(config=None, noise: bool = False) -> tuple[CellEnv, SimWorld]:
    config = config or load_cell_config()
    world = SimWorld(config)
    kinematics = Kinematics(config.robot.tcp_offset)
    env = CellEnv(SimArm(world), SimCamera(world, noise=noise), config, kinematics, world)
    return env, world


def coarse_camera(config):
    """The cell with a 160 x 120 camera: same view, 16x fewer pixels to render, for tests whose
    outcome does not depend on the heightmap (grasp success is the jaw gap)."""
    camera = dataclasses.replace(config.camera, width=160, height=120, fx=config.camera.fx / 4,
                                 fy=config.camera.fy / 4, cx=config.camera.cx / 4, cy=config.camera.cy / 4)
    return dataclasses.replace(config, camera=camera)


def footprint_width(shape: str, size, lying: bool, across: float) -> float:
    """The object's extent along direction `across` (radians, in its own frame)."""
    if shape == "cylinder" and not lying:
        return size[0]
    ex, ey = (size[2], size[0]) if lying else (size[0], size[1])
    return abs(ex * np.cos(across)) + abs(ey * np.sin(across))


@pytest.fixture(scope="module")
def cell():
    return make_env()


def test_scripted_grasps_at_object_centres_succeed_and_end_in_the_bin(tmp_path):
    """Every shape at every rotation bin whose jaws fit across it; five isolated objects a scene."""
    env, world = make_env(coarse_camera(load_cell_config()))
    yaw = 0.3
    trials = [(label, k) for label, (size, lying) in SHAPES.items() for k in range(ROTATIONS)
              if footprint_width(label.split("-")[0], size, lying, k * 2 * np.pi / ROTATIONS - yaw) <= FITS]
    results: dict[str, list[bool]] = {}
    for first in range(0, len(trials), len(POSITIONS)):
        chunk = trials[first:first + len(POSITIONS)]
        objects = [{"shape": label.split("-")[0], "size": list(SHAPES[label][0]), "lying": SHAPES[label][1],
                    "pose": [x, y, float(np.degrees(yaw))]}
                   for (label, _), (x, y) in zip(chunk, POSITIONS[:len(chunk)], strict=True)]
        env.reset(write_scene(tmp_path, objects, f"grasps-{first}"), seed=first)
        for name, (label, k), obj in zip(world.object_names, chunk, objects, strict=True):
            centre = world.object_poses()[name][:3, 3]
            top = env.config.workspace.table_z + (obj["size"][0] if obj["lying"] else obj["size"][2])
            result = env.step(Primitive("grasp", (centre[0], centre[1], top), k * 2 * np.pi / ROTATIONS))
            assert result.outcome.success == (name in world.objects_in_bin()), (
                label, k, result.outcome, {n: p[:3, 3].round(3) for n, p in world.object_poses().items()})
            assert result.outcome.reward == (GRASP_REWARD if result.outcome.success else 0.0)
            results.setdefault(label, []).append(result.outcome.success)
        assert result.completed == (not world.objects_in_workspace())
    attempts = sum(len(r) for r in results.values())
    assert set(results) == set(SHAPES)
    assert attempts >= 25
    assert sum(sum(r) for r in results.values()) / attempts >= 0.95, results


def test_grasp_on_empty_table_fails(cell, tmp_path):
    env, world = cell
    env.reset(write_scene(tmp_path, [{"shape": "cube", "size": [0.025] * 3, "pose": [0.12, 0.54, 0.0]}]), 0)
    before = world.object_poses()["obj_00"].copy()
    result = env.step(Primitive("grasp", (-0.05, 0.35, env.config.workspace.table_z), 0.0))
    assert not result.outcome.success and not result.outcome.refused
    assert result.outcome.reward == 0.0
    assert result.outcome.gripper_width < 0.002
    np.testing.assert_allclose(world.object_poses()["obj_00"], before, atol=1e-4)
    assert not result.done


def test_grasp_whose_jaw_would_land_on_a_neighbour_stops_above_it(cell, tmp_path):
    """A tall cylinder stands where one open jaw of a grasp at a cube would come down: the descent
    stops with the tips above the cylinder (seen in the heightmap), so the cylinder is neither driven
    into the table nor flung away, and the grasp, closing above the low cube, fails."""
    env, world = cell
    cube, cylinder = [0.022] * 3, [0.024, 0.024, 0.042]
    jaw_centre = 0.033 / 2 + 0.0275 / 2  # open gap / 2 + plate thickness / 2, along the closing axis
    env.reset(write_scene(tmp_path, [
        {"shape": "cube", "size": cube, "pose": [0.0, 0.42, 0.0]},
        {"shape": "cylinder", "size": cylinder, "pose": [jaw_centre, 0.42, 0.0]},
    ]), 0)
    before = {name: pose[:3, 3].copy() for name, pose in world.object_poses().items()}
    table = env.config.workspace.table_z
    primitive = Primitive("grasp", (0.0, 0.42, table + cube[2]), 0.0)
    floor = env.grasp_floor(primitive, env.observe().heightmaps)
    assert floor == pytest.approx(table + cylinder[2] + 0.0032 + 0.003, abs=0.003)
    result = env.step(primitive)
    assert not result.outcome.success and not result.outcome.refused
    for name, pose in world.object_poses().items():
        np.testing.assert_allclose(pose[:3, 3], before[name], atol=0.005, err_msg=name)
    assert not result.done


@pytest.mark.parametrize("phi", [0.0, np.pi / 2, 5 * np.pi / 4])
def test_push_moves_an_isolated_cube_five_centimetres(cell, tmp_path, phi):
    env, world = cell
    centre = np.array([0.0, 0.42]) - 0.025 * np.array([np.cos(phi), np.sin(phi)])
    scene = write_scene(tmp_path, [{"shape": "cube", "size": [0.025] * 3,
                                    "pose": [*centre.tolist(), float(np.degrees(phi))]}])
    env.reset(scene, 0)
    start = world.object_poses()["obj_00"][:2, 3]
    direction = np.array([np.cos(phi), np.sin(phi)])
    # closed jaws lead 28 mm ahead of the tcp: start them 4 mm behind the cube's face
    tcp = start - (0.0125 + 0.028 + 0.004) * direction
    result = env.step(Primitive("push", (tcp[0], tcp[1], env.config.workspace.table_z), phi))
    moved = world.object_poses()["obj_00"][:2, 3] - start
    assert float(moved @ direction) == pytest.approx(0.05, abs=0.01)
    assert abs(float(moved @ np.array([-direction[1], direction[0]]))) < 0.01
    assert result.outcome.success and result.outcome.reward == PUSH_REWARD
    assert result.outcome.changed_pixels > 300


def test_unreachable_and_unsafe_primitives_are_refused_without_moving_the_arm(cell, tmp_path):
    env, world = cell
    env.reset(write_scene(tmp_path, [{"shape": "cube", "size": [0.025] * 3, "pose": [0.0, 0.42, 0.0]}]), 0)
    q_before, t_before = env.robot.joint_positions(), world.data.time
    for primitive, reason in [
        (Primitive("grasp", (0.40, 0.42, -0.35), 0.0), "outside the workspace"),
        (Primitive("grasp", (0.0, 0.42, 0.60), 0.0), ""),  # an 'object' 1 m tall: above every limit
    ]:
        result = env.step(primitive)
        assert result.outcome.refused and not result.outcome.success, result.outcome
        assert reason in result.outcome.reason
        assert result.outcome.reward == 0.0
        np.testing.assert_array_equal(env.robot.joint_positions(), q_before)
        assert world.data.time == t_before
    assert env.consecutive_failures == 2


def test_planner_refuses_out_of_reach_points_before_anything_moves():
    config = load_cell_config()
    wide = dataclasses.replace(config, workspace=dataclasses.replace(config.workspace, x_max=1.2))
    kinematics = Kinematics(config.robot.tcp_offset)
    planner = MotionPlanner(kinematics, SafetyLimits.from_config(wide, kinematics), wide)
    park = np.radians(config.robot.park_deg)
    with pytest.raises((UnreachableError, SafetyError)):
        planner.plan_grasp(1.0, 0.42, -0.36, 0.0, park)
    with pytest.raises((UnreachableError, SafetyError)):
        planner.plan_push(1.0, 0.42, -0.375, 0.0, park)


def test_grasp_plan_is_a_straight_tool_path_pointing_down():
    config = load_cell_config()
    kinematics = Kinematics(config.robot.tcp_offset)
    planner = MotionPlanner(kinematics, SafetyLimits.from_config(config, kinematics), config)
    plan = planner.plan_grasp(0.05, 0.45, -0.35, 0.4, np.radians(config.robot.park_deg))
    names = ["open", "approach", "descend", "close", "lift", "carry", "lower", "release", "rise"]
    assert [s.name for s in plan.segments] == names
    for segment in plan.segments:
        if not isinstance(segment, MoveSegment) or segment.name == "approach":
            continue
        tcp = np.array([kinematics.fk(q, frame="tcp") for q in segment.q])
        ends = tcp[[0, -1], :3, 3]
        direction = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
        off_line = np.linalg.norm(np.cross(tcp[:, :3, 3] - ends[0], direction), axis=1)
        assert off_line.max() < 2e-4, segment.name  # on the straight line within 0.2 mm
        assert np.all(tcp[:, 2, 2] < -0.9999), segment.name  # tool z points down
        jaw_axis = tcp[:, :3, 1]
        assert np.all(np.abs(jaw_axis[:, 0] * np.sin(0.4) - jaw_axis[:, 1] * np.cos(0.4)) < 1e-4)
    bin_x, bin_y = config.bin.center
    final = kinematics.fk(plan.final_q, frame="tcp")[:3, 3]
    assert final[:2] == pytest.approx([bin_x, bin_y], abs=1e-4)



def test_push_towards_the_edge_is_shortened_along_its_direction():
    config = load_cell_config()
    kinematics = Kinematics(config.robot.tcp_offset)
    planner = MotionPlanner(kinematics, SafetyLimits.from_config(config, kinematics), config)
    ws = config.workspace
    phi = np.radians(30.0)
    plan = planner.plan_push(ws.x_max - 0.02, 0.40, ws.table_z, phi, np.radians(config.robot.park_deg))
    assert plan.info["push_length"] == pytest.approx(0.02 / np.cos(phi))
    push = plan.segments[plan.index("push")]
    start, end = (kinematics.fk(q, frame="tcp")[:3, 3] for q in push.q[[0, -1]])
    assert end[0] == pytest.approx(ws.x_max, abs=1e-4)
    assert np.arctan2(end[1] - start[1], end[0] - start[0]) == pytest.approx(phi, abs=1e-3)


def test_the_no_slip_solver_runs_only_while_the_jaws_hold_something(cell, tmp_path):
    """It keeps a held block from creeping out of the pads (and then shooting off at the carry's
    start), and costs as much as the rest of a physics step: on while holding, off otherwise."""
    env, world = cell
    env.reset(write_scene(tmp_path, [{"shape": "cube", "size": [0.025] * 3, "pose": [0.0, 0.42, 0.0]}]), 0)
    table = env.config.workspace.table_z
    plan = env.planner.plan_grasp(0.0, 0.42, table + 0.025, 0.0, env.robot.joint_positions())
    names = [segment.name for segment in plan.segments]
    close, release = names.index("close"), names.index("release")
    env.execute(plan, stop=close)
    assert world.model.opt.noslip_iterations == 0  # approaching: nothing held
    env.execute(plan, start=close, stop=release)
    assert world.model.opt.noslip_iterations > 0  # lifted, carried and lowered in the jaws
    env.execute(plan, start=release)
    assert world.model.opt.noslip_iterations == 0
    assert world.objects_in_bin() == ["obj_00"]
    empty = env.planner.plan_grasp(-0.05, 0.35, table, 0.0, env.robot.joint_positions())
    env.execute(empty, stop=[segment.name for segment in empty.segments].index("lift"))
    assert world.model.opt.noslip_iterations == 0  # closed on nothing
