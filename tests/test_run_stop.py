"""Stopping a run: the viewer's Stop (RunControl.request_stop) aborts a real-arm motion in flight,
within a second, and nothing moves afterwards."""

import threading
import time

import numpy as np
import pytest
from helpers import full_speed_config

from twin.real import hrss_protocol as hp
from twin.real.cell import GuardedRobot, RunStopped, guard_stop
from twin.real.emulator import Emulator, EmulatorSettings
from twin.real.hrss_robot import HRSSRobot
from twin.runtime import RunControl


def test_stop_listeners_hear_a_stop_once_and_the_loop_stops():
    control, heard = RunControl(), []
    control.on_stop(lambda: heard.append("stop"))
    control.request_stop()
    control.request_stop()
    assert heard == ["stop"]
    assert control.wait_turn(timeout=0.1) is False


@pytest.fixture
def cell(tmp_path):
    config = full_speed_config()
    emu = Emulator(config, EmulatorSettings(ports=(0, 0, 0), camera=False, log_path=tmp_path / "log.jsonl"))
    emu.start()
    robot = HRSSRobot.from_config("127.0.0.1", config, emu.ports, override_pct=30)
    robot.connect()
    robot.enable()
    yield emu, robot
    robot.close()
    emu.stop()


def test_the_viewers_stop_aborts_the_motion_in_flight(cell):
    emu, robot = cell
    control = RunControl()
    stop = guard_stop(control, robot.stop)
    guarded = GuardedRobot(robot, stop, assume_yes=True, dry_run=False)
    start = robot.joint_positions()
    goal = start + np.radians([40.0, 0, 0, 0, 0, 0])
    failure = {}

    def move():
        try:
            guarded.follow_trajectory(np.array([0.0, 4.0]), np.vstack([start, goal]))
        except Exception as error:  # the motion must end with an error, not complete
            failure["error"] = error
            failure["at"] = time.monotonic()

    mover = threading.Thread(target=move)
    mover.start()
    time.sleep(0.5)
    pressed = time.monotonic()
    control.request_stop()  # what the viewer's Stop button calls
    mover.join(timeout=5)
    assert "error" in failure, "the motion ran to its end"
    assert failure["at"] - pressed < 1.0
    reached = robot.joint_positions()
    assert abs(reached[0] - goal[0]) > np.radians(5)  # stopped well short of the goal
    names = [r["name"] for r in emu.log_records()]
    assert hp.CommandId.MOTION_ABORT.name in names
    with pytest.raises(RunStopped, match="stopped from the viewer"):
        guarded.follow_trajectory(np.array([0.0, 1.0]), np.vstack([reached, start]))
