"""SafetyLimits refuses every kind of unsafe joint trajectory, naming the limit, and passes safe ones."""

from __future__ import annotations

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.errors import SafetyError
from twin.kinematics import Kinematics
from twin.motion import tool_down_pose
from twin.safety import SafetyLimits


@pytest.fixture(scope="module")
def config():
    return load_cell_config()


@pytest.fixture(scope="module")
def kinematics(config):
    return Kinematics(config.robot.tcp_offset)


@pytest.fixture(scope="module")
def limits(config, kinematics):
    return SafetyLimits.from_config(config, kinematics)


@pytest.fixture(scope="module")
def park(config):
    return np.radians(config.robot.park_deg)


def _above_table(kinematics, config, height, x=0.0, y=0.42, q_current=None):
    pose = tool_down_pose(x, y, config.workspace.table_z + height, 0.0)
    return kinematics.ik(pose, frame="tcp", q_current=q_current)


def test_safe_move_from_park_to_above_the_workspace_passes(limits, kinematics, config, park):
    target = _above_table(kinematics, config, 0.10, q_current=park)
    q = np.linspace(park, target, 40)
    limits.check_joint_trajectory(np.linspace(0.0, 2.0, 40), q)


def test_joint_limit_is_named(limits, park):
    beyond = park.copy()
    beyond[2] = limits.upper[2] + 0.05
    with pytest.raises(SafetyError, match=r"joint limit: J3 = .* beyond its limit"):
        limits.check_joint_trajectory(np.array([0.0, 1.0]), np.vstack([park, beyond]))


def test_speed_cap_is_named(limits, park):
    fast = park.copy()
    fast[0] -= 1.0  # 1 rad in 0.1 s = 573 deg/s > J1's 360 deg/s
    with pytest.raises(SafetyError, match=r"joint speed cap: J1 .* cap 360.0 deg/s"):
        limits.check_joint_trajectory(np.array([0.0, 0.1]), np.vstack([park, fast]))
    limits.check_joint_trajectory(np.array([0.0, 0.5]), np.vstack([park, fast]))  # 115 deg/s: fine


def test_tcp_outside_the_tool_box_is_refused(limits, kinematics, config):
    # tool pointing down beside the robot at x = 0.5, outside the box's x <= 0.45
    q = kinematics.ik(tool_down_pose(0.50, 0.25, -0.20, 0.0), frame="tcp")
    with pytest.raises(SafetyError, match=r"tool box: tcp x = 0.500 m is outside"):
        limits.check_joint_trajectory(np.array([0.0]), q[None, :])


def test_link_point_below_the_floor_is_refused(limits, kinematics, config):
    # tcp 4 mm above the table is inside the tool box (z >= table + 3 mm), but the jaw tips reach
    # 3.2 mm below the tcp: below the link floor (table + 5 mm)
    q = _above_table(kinematics, config, 0.004)
    assert kinematics.fk(q, frame="tcp")[2, 3] > config.safety.tool_box_min[2]
    with pytest.raises(SafetyError, match=r"link floor: a link point would reach z = -0.37"):
        limits.check_joint_trajectory(np.array([0.0]), q[None, :])
    limits.check_joint_trajectory(np.array([0.0]), _above_table(kinematics, config, 0.012)[None, :])


class _DippingKinematics:
    """A one-point 'robot' whose point dips 10 cm below z = -0.3 halfway between q0 = 0 and q0 = 1."""

    lower = -np.full(6, 4.0)
    upper = np.full(6, 4.0)

    def fk(self, q, frame="tcp"):
        pose = np.eye(4)
        pose[:3, 3] = (0.0, 0.4, 0.0)
        return pose

    def link_points(self, q):
        return np.array([[0.0, 0.4, -0.3 - 0.1 * np.sin(np.pi * np.clip(q[0], 0, 1))]])


def test_path_between_safe_waypoints_is_checked(config):
    limits = SafetyLimits.from_config(config, _DippingKinematics())
    q = np.zeros((2, 6))
    q[1, 0] = 1.0
    limits.check_configuration(q[0])
    limits.check_configuration(q[1])
    with pytest.raises(SafetyError, match="link floor"):
        limits.check_joint_trajectory(np.array([0.0, 10.0]), q)


@pytest.mark.parametrize(
    ("times", "q", "message"),
    [
        (np.array([0.0, 1.0]), np.zeros((2, 5)), "K x 6"),
        (np.array([0.0, 0.0]), np.zeros((2, 6)), "strictly increase"),
        (np.array([0.0, 1.0]), np.full((2, 6), np.nan), "non-finite"),
    ],
)
def test_malformed_trajectories_are_refused(limits, times, q, message):
    with pytest.raises(SafetyError, match=message):
        limits.check_joint_trajectory(times, q)


def test_q_start_checks_the_way_to_the_first_waypoint(limits, park):
    far = park.copy()
    far[0] -= 1.0
    with pytest.raises(SafetyError, match="joint speed cap: J1"):
        limits.check_joint_trajectory(np.array([0.1]), far[None, :], q_start=park)
