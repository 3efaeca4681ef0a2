"""Primitives planned by the twin's motion planner and sent through the HRSS driver really push and
grasp objects in the emulator's own physics (what real mode's end-to-end run relies on)."""

import contextlib

import numpy as np
from helpers import full_speed_config

from twin.env import GRASP_SUCCESS_GAP
from twin.motion import MotionPlanner, MoveSegment
from twin.real.emulator import Emulator, EmulatorSettings
from twin.real.hrss_robot import HRSSRobot


def execute(robot: HRSSRobot, plan) -> list[float]:
    """Run a plan's segments on the robot; the jaw gaps measured after each close."""
    gaps = []
    for segment in plan.segments:
        if isinstance(segment, MoveSegment):
            robot.follow_trajectory(segment.times, segment.q)
        elif segment.action == "close":
            gaps.append(robot.gripper_close(segment.force))
        else:
            robot.gripper_open()
    return gaps


@contextlib.contextmanager
def one_cube_cell():
    """The emulated cell with one cube (random-1, seed 3) and the driver on it, enabled."""
    config = full_speed_config()
    settings = EmulatorSettings(ports=(0, 0, 0), camera=False, scenario="random-1", seed=3)
    with (
        Emulator(config, settings) as emulator,
        HRSSRobot.from_config("127.0.0.1", config, emulator.ports, override_pct=100) as robot,
    ):
        robot.enable()
        world = emulator.cell.world
        (name,) = world.object_names
        yield config, emulator, robot, world, name


def plan_grasp_across(planner, robot, world, name):
    """A grasp at the object's centre, jaws across its yaw."""
    pose = world.object_poses()[name]
    top = pose[2, 3] + world.objects[name].extents[2] / 2
    yaw = np.arctan2(pose[1, 0], pose[0, 0])
    return planner.plan_grasp(pose[0, 3], pose[1, 3], top, yaw + np.pi / 2, robot.joint_positions())


def test_push_then_grasp_a_cube_in_the_emulated_cell():
    with one_cube_cell() as (config, emulator, robot, world, name):
        assert world.objects[name].shape == "cube"
        planner = MotionPlanner(robot.safety.kinematics, robot.safety, config)
        table = config.workspace.table_z

        before = world.object_poses()[name][:3, 3]
        push = planner.plan_push(before[0] - 0.04, before[1], table, 0.0, robot.joint_positions())
        execute(robot, push)
        after = world.object_poses()[name][:3, 3]
        assert after[0] - before[0] > 0.02, (before, after)  # pushed along +x by the closed jaws
        assert abs(after[1] - before[1]) < 0.02

        grasp = plan_grasp_across(planner, robot, world, name)
        (gap,) = execute(robot, grasp)
        assert gap > GRASP_SUCCESS_GAP  # the jaws stopped on the cube
        assert world.objects_in_bin() == [name]


def test_slow_jaws_closing_on_a_cube_stop_on_it_and_report_holding():
    """At 5 mm/s per jaw the gripper's setpoint needs 3.2 s to travel to "closed", longer than the
    driver's 3 s for jaws that never move; the jaws stop on the cube well before. The emulator
    reports them stopped once they do (not once the setpoint arrives), and the driver returns the
    held gap instead of failing with "gripper still moving"."""
    from twin.real import hrss_protocol as hp
    from twin.real.gripper import GripperSettings, XEG32Gripper

    with one_cube_cell() as (config, emulator, robot, world, name):
        planner = MotionPlanner(robot.safety.kinematics, robot.safety, config)
        grasp = plan_grasp_across(planner, robot, world, name)
        slow = XEG32Gripper(robot.client, GripperSettings(speed_mm_s=5))
        close = next(i for i, s in enumerate(grasp.segments) if not isinstance(s, MoveSegment)
                     and s.action == "close")
        for segment in grasp.segments[:close]:
            if isinstance(segment, MoveSegment):
                robot.follow_trajectory(segment.times, segment.q)
            elif segment.action == "open":
                robot.gripper_open()
        gap = slow.close(1.0)
        cell = emulator.cell
        setpoint = float(cell.world.data.ctrl[cell._gripper])
        assert gap > GRASP_SUCCESS_GAP  # on the cube
        assert robot.client.gripper_state()[1] == hp.GripperMotion.STOPPED
        assert abs(setpoint - cell._jaw_closed) > 1e-3, "the setpoint had arrived: no holding was seen"
