"""The pose generator: every pose reachable, safe, in view, spread in rotation, on a short path."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.board import BoardSpec
from calibration.pose_plan import (
    PosePlanError,
    PosePlanParams,
    board_in_view,
    board_outline,
    nominal_board_mount,
    order_by_travel,
    plan_poses,
    project,
)
from calibration.transforms import invert, pose_error
from calibration.twin_check import TwinCheck
from twin.config import load_cell_config
from twin.kinematics import Kinematics
from twin.motion import MotionPlanner
from twin.safety import SafetyLimits

CONFIG = load_cell_config()
BOARD = BoardSpec()


@pytest.fixture(scope="module")
def planned():
    kinematics = Kinematics(CONFIG.robot.tcp_offset)
    limits = SafetyLimits.from_config(CONFIG, kinematics)
    planner = MotionPlanner(kinematics, limits, CONFIG)
    twin = TwinCheck(CONFIG, BOARD, nominal_board_mount(BOARD))
    start = np.radians(CONFIG.robot.park_deg)
    plan = plan_poses(
        kinematics,
        CONFIG.camera.pose,
        CONFIG.camera.intrinsics,
        BOARD,
        start,
        limits.check_configuration,
        planner.plan_joint_move,
        limits.max_speed,
        seed=5,
        params=PosePlanParams(count=20),
        twin=twin,
        via_candidates=(np.radians(CONFIG.robot.home_deg),),
    )
    return kinematics, limits, planner, twin, start, plan


def test_every_pose_is_reachable_and_puts_the_board_where_planned(planned) -> None:
    kinematics, limits, _, _, _, plan = planned
    assert len(plan.poses) == 20
    mount = nominal_board_mount(BOARD)
    for pose in plan.poses:
        assert kinematics.within_limits(pose.joints)
        limits.check_configuration(pose.joints)
        board = kinematics.fk(pose.joints, frame="flange") @ mount
        mm, deg = pose_error(board, pose.base_from_board)
        assert mm < 0.01 and deg < 0.01


def test_every_pose_shows_the_whole_board_unhidden_to_the_camera(planned) -> None:
    kinematics, _, _, twin, _, plan = planned
    intrinsics = CONFIG.camera.intrinsics
    for pose in plan.poses:
        board = kinematics.fk(pose.joints, frame="flange") @ nominal_board_mount(BOARD)
        uv = project(board_outline(BOARD), invert(CONFIG.camera.pose) @ board, intrinsics)
        assert np.all((uv > 0) & (uv < [intrinsics.width, intrinsics.height]))
        assert board_in_view(board, CONFIG.camera.pose, intrinsics, BOARD, 50.0, 55.0)
        assert twin.board_visible(pose.joints, board)
        assert twin.collisions(pose.joints) == []


def test_rotations_are_spread_about_every_axis(planned) -> None:
    tilts = np.array([p.tilt_deg for p in planned[-1].poses])
    assert np.all(tilts.max(axis=0) > 15) and np.all(tilts.min(axis=0) < -15)
    assert np.all(np.abs(tilts) <= 30.0 + 1e-9)


def test_every_leg_of_the_tour_is_a_safe_move(planned) -> None:
    _, _, planner, _, start, plan = planned
    previous = start
    for pose in plan.poses:
        for target in [*pose.via, pose.joints]:
            planner.plan_joint_move(previous, target)  # raises SafetyError if not safe
            previous = target
    for target in [*plan.return_via, start]:
        planner.plan_joint_move(previous, target)
        previous = target


def test_the_tour_is_shorter_than_random_orders(planned) -> None:
    _, limits, _, _, start, plan = planned
    joints = [p.joints for p in plan.poses]

    def travel(order: list[int]) -> float:
        points = [start, *[joints[i] for i in order]]
        return sum(
            float(np.max(np.abs(b - a) / limits.max_speed))
            for a, b in zip(points[:-1], points[1:], strict=True)
        )

    greedy = travel(list(range(len(joints))))  # the plan is already in travel order
    rng = np.random.default_rng(0)
    assert greedy < np.median([travel(list(rng.permutation(len(joints)))) for _ in range(50)]) * 0.7
    assert order_by_travel(joints, start, limits.max_speed) == list(range(len(joints)))


def test_a_camera_the_arm_cannot_serve_is_a_clear_error() -> None:
    kinematics = Kinematics(CONFIG.robot.tcp_offset)
    limits = SafetyLimits.from_config(CONFIG, kinematics)
    far_camera = CONFIG.camera.pose.copy()
    far_camera[:3, 3] = [0.0, 2.5, 0.225]  # 2.5 m away: nothing under it is reachable
    with pytest.raises(PosePlanError, match="reachable"):
        plan_poses(
            kinematics,
            far_camera,
            CONFIG.camera.intrinsics,
            BOARD,
            np.radians(CONFIG.robot.park_deg),
            limits.check_configuration,
            lambda a, b: None,
            limits.max_speed,
            seed=0,
            params=PosePlanParams(count=5, max_candidates=50),
        )
