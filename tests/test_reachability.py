"""The whole workspace is reachable with the gripper pointing down at all 16 rotations (IK only) on a
1 cm grid at the lowest grasp/push height, its border at the approach height, and every drop spot
over the bin."""

from __future__ import annotations

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.kinematics import Kinematics
from twin.motion import DEFAULT_PARAMS, bin_drop_spots, tool_down_pose
from twin.safety import SafetyLimits

ROTATIONS = 16
GRID = 0.01  # m


@pytest.fixture(scope="module")
def cell():
    config = load_cell_config()
    kinematics = Kinematics(config.robot.tcp_offset)
    return config, kinematics, SafetyLimits.from_config(config, kinematics)


def _serpentine(config) -> list[tuple[float, float]]:
    """The 1 cm grid over the workspace, edges included, row by row in alternating directions so
    each IK is seeded with its neighbour's solution."""
    ws = config.workspace
    xs = np.linspace(ws.x_min, ws.x_max, int(round((ws.x_max - ws.x_min) / GRID)) + 1)
    ys = np.linspace(ws.y_min, ws.y_max, int(round((ws.y_max - ws.y_min) / GRID)) + 1)
    return [(float(x), float(y)) for i, y in enumerate(ys) for x in (xs if i % 2 == 0 else xs[::-1])]


def _check_reachable(config, kinematics, limits, points, z) -> None:
    failures = []
    # phi and phi + pi are the same tool for the symmetric gripper, but both are checked: the
    # second comes from the first by turning J6 half a turn, which must stay inside J6's limits
    for k in range(ROTATIONS // 2):
        phi = k * 2 * np.pi / ROTATIONS
        q = np.radians(config.robot.park_deg)
        for x, y in points:
            try:
                q = kinematics.ik(tool_down_pose(x, y, z, phi), frame="tcp", q_current=q)
                limits.check_configuration(q)
            except Exception as error:  # collect all, report a few
                failures.append((k, x, y, str(error)))
                continue
            flipped = q.copy()
            flipped[5] += np.pi if q[5] + np.pi <= kinematics.upper[5] else -np.pi
            assert kinematics.lower[5] <= flipped[5] <= kinematics.upper[5]
            pose = kinematics.fk(flipped, frame="tcp")
            assert np.allclose(pose[:3, 3], (x, y, z), atol=1e-6)
            assert np.allclose(pose[:3, 1], -tool_down_pose(x, y, z, phi)[:3, 1], atol=1e-6)
    assert not failures, f"{len(failures)} unreachable, e.g. {failures[:3]}"


def test_every_grid_point_is_reachable_at_all_rotations_at_grasp_height(cell):
    """The lowest tcp height any primitive uses (the links are closest to the table there)."""
    config, kinematics, limits = cell
    points = _serpentine(config)
    assert len(points) == 31 * 31
    z = config.workspace.table_z + DEFAULT_PARAMS.min_tcp_height
    _check_reachable(config, kinematics, limits, points, z)


def test_workspace_border_is_reachable_at_approach_height(cell):
    """Above the objects, where approaches start: the border of the grid (the farthest and nearest
    points from the base; the inside is no harder)."""
    config, kinematics, limits = cell
    ws = config.workspace
    border = [(x, y) for x, y in _serpentine(config)
              if min(abs(x - ws.x_min), abs(x - ws.x_max), abs(y - ws.y_min), abs(y - ws.y_max)) < 1e-9]
    assert len(border) == 4 * 30
    height = DEFAULT_PARAMS.min_tcp_height + DEFAULT_PARAMS.approach_height + 0.05  # a 5 cm block
    _check_reachable(config, kinematics, limits, border, ws.table_z + height)


def test_every_drop_spot_over_the_bin_is_reachable(cell):
    config, kinematics, limits = cell
    z = config.workspace.table_z + DEFAULT_PARAMS.carry_height
    spots = bin_drop_spots(config)
    assert len(spots) >= 16  # the largest scene: 16 objects, one spot each
    (cx, cy), (sx, sy) = config.bin.center, config.bin.size
    for x, y in spots:
        assert abs(x - cx) < sx / 2 and abs(y - cy) < sy / 2
        for k in range(ROTATIONS // 2):
            q = kinematics.ik(tool_down_pose(x, y, z, k * 2 * np.pi / ROTATIONS), frame="tcp")
            limits.check_configuration(q)


def test_primitives_anywhere_in_the_workspace_plan_safely_from_and_back_to_park(cell):
    """Whole plans, not just poses: straight descents, pushes clipped to the workspace, the carry to
    each drop spot and the joint-space moves in between all pass the safety checks."""
    from twin.motion import MotionPlanner

    config, kinematics, limits = cell
    planner = MotionPlanner(kinematics, limits, config)
    park = np.radians(config.robot.park_deg)
    spots = bin_drop_spots(config)
    ws = config.workspace
    rng = np.random.default_rng(11)
    for i in range(15):
        x, y = rng.uniform(ws.x_min, ws.x_max), rng.uniform(ws.y_min, ws.y_max)
        phi = int(rng.integers(ROTATIONS)) * 2 * np.pi / ROTATIONS
        grasp = planner.plan_grasp(x, y, ws.table_z + 0.03, phi, park, spots[i % len(spots)])
        push = planner.plan_push(x, y, ws.table_z, phi, park)
        for plan in (grasp, push):
            planner.plan_joint_move(plan.final_q, park)
