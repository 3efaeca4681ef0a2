"""HRSSRobot against the emulator: safety is checked before anything is sent (the emulator's command
log proves refused motions never reached it), the override cap holds, trajectories arrive as the
spline points the plan asked for, and the arm and gripper really move."""

import time

import numpy as np
import pytest
from helpers import full_speed_config

from twin.config import load_cell_config
from twin.errors import SafetyError
from twin.poses import xyzabc_to_matrix
from twin.real import hrss_protocol as hp
from twin.real.emulator import Emulator, EmulatorSettings
from twin.real.gripper import GripperSettings, XEG32Gripper
from twin.real.hrss_client import ClientSettings, ControllerError, HRSSClient, NotReadyError
from twin.real.hrss_robot import HRSSRobot

HOME = np.radians([0.0, 0.0, 0.0, 0.0, -90.0, 0.0])
MOTION_NAMES = {c.name for c in hp.MOTION_COMMANDS}




@pytest.fixture(scope="module")
def emulator(tmp_path_factory):
    log = tmp_path_factory.mktemp("emulator") / "commands.jsonl"
    emu = Emulator(full_speed_config(), EmulatorSettings(ports=(0, 0, 0), camera=False, log_path=log)).start()
    yield emu
    emu.stop()


@pytest.fixture
def robot(emulator):
    robot = HRSSRobot.from_config("127.0.0.1", full_speed_config(), emulator.ports, override_pct=100)
    robot.connect()
    robot.enable()
    yield robot
    robot.close()


def motion_records(emulator, since: int = 0) -> list[dict]:
    return [r for r in emulator.log_records()[since:] if r["name"] in MOTION_NAMES]


def go_home(robot: HRSSRobot) -> None:
    robot.move_to(HOME)
    np.testing.assert_allclose(robot.joint_positions(), HOME, atol=np.radians(0.25))


def test_trajectory_goes_out_as_spline_points_and_the_arm_follows(emulator, robot):
    go_home(robot)
    seen = len(emulator.log_records())
    times = np.linspace(0.0, 0.6, 7)
    positions = HOME + np.outer(times / 0.6, np.radians([12.0, -8.0, 6.0, 0.0, 10.0, 25.0]))
    robot.follow_trajectory(times, positions)
    sent = motion_records(emulator, seen)
    assert [r["name"] for r in sent] == ["LINEAR_SPLINE_POINT"] * 6  # the start point is where the arm is
    np.testing.assert_allclose([r["args"]["time_s"] for r in sent], np.diff(times), atol=1e-3)
    np.testing.assert_allclose([r["args"]["joints_deg"] for r in sent], np.degrees(positions[1:]), atol=1e-3)
    assert all(r["result"] == 0 for r in sent)
    np.testing.assert_allclose(robot.joint_positions(), positions[-1], atol=np.radians(0.25))


def test_out_of_limit_trajectory_is_refused_and_never_sent(emulator, robot):
    go_home(robot)
    seen = len(emulator.log_records())
    beyond = HOME + np.radians([0.0, 100.0, 0.0, 0.0, 0.0, 0.0])  # J2 limit +85 deg
    with pytest.raises(SafetyError, match="joint limit: J2"):
        robot.follow_trajectory(np.array([1.0, 2.0]), np.vstack([HOME, beyond]))
    with pytest.raises(SafetyError, match="joint limit: J2"):
        robot.move_to(beyond)
    assert motion_records(emulator, seen) == []


def test_tool_below_the_table_is_refused_and_never_sent(emulator, robot):
    go_home(robot)
    seen = len(emulator.log_records())
    under_table = HOME + np.radians([0.0, -100.0, 50.0, 0.0, 0.0, 0.0])  # tcp z = -0.415 m
    times = np.linspace(0.0, 3.0, 11)
    path = HOME + np.outer(times / 3.0, under_table - HOME)
    with pytest.raises(SafetyError, match="tool box: tcp z|link floor"):
        robot.follow_trajectory(times, path)
    with pytest.raises(SafetyError, match="tool box: tcp z|link floor"):
        robot.move_to(under_table)
    assert motion_records(emulator, seen) == []


def test_too_fast_and_misplaced_trajectories_are_refused(emulator, robot):
    go_home(robot)
    seen = len(emulator.log_records())
    with pytest.raises(SafetyError, match="joint speed cap: J1"):
        robot.follow_trajectory(np.array([0.05]), (HOME + np.radians([60.0, 0, 0, 0, 0, 0]))[None, :])
    away = HOME + np.radians([10.0, 0, 0, 0, 0, 0])
    with pytest.raises(SafetyError, match="starts 10.00 deg from the measured joints"):
        robot.follow_trajectory(np.array([0.0, 1.0]), np.vstack([away, away]))
    assert motion_records(emulator, seen) == []


def test_override_is_capped_by_the_cell_config(emulator):
    config = load_cell_config()  # shipped cap: 20 %
    with pytest.raises(SafetyError, match="override 50 % exceeds the cell's cap 20 %"):
        HRSSRobot.from_config("127.0.0.1", config, emulator.ports, override_pct=50)
    seen = len(emulator.log_records())
    with HRSSRobot.from_config("127.0.0.1", config, emulator.ports) as capped:
        capped.enable()
        with pytest.raises(SafetyError, match="exceeds the cell's cap"):
            capped.set_override(21)
        assert capped.client.override() == 20
    overrides = [
        r["args"]["p"][0] for r in emulator.log_records()[seen:] if r["name"] == "SET_OVERRIDE_RATIO"
    ]
    assert overrides == [20]


def test_override_changed_behind_the_drivers_back_blocks_motion(emulator):
    config = load_cell_config()  # cap 20 %
    with HRSSRobot.from_config("127.0.0.1", config, emulator.ports) as robot:
        robot.enable()
        other = HRSSClient("127.0.0.1", emulator.ports)
        other.connect()
        other.set_override(90)  # someone at the pendant or another program
        other.close()
        seen = len(emulator.log_records())
        q = robot.joint_positions()
        with pytest.raises(SafetyError, match="override is 90 %, not the 20 %"):
            robot.follow_trajectory(np.array([1.0]), (q + np.radians([2.0, 0, 0, 0, 0, 0]))[None, :])
        assert motion_records(emulator, seen) == []
        robot.enable()
        assert robot.client.override() == 20


def test_override_slows_the_same_trajectory(emulator, robot):
    go_home(robot)
    times = np.linspace(0.0, 0.4, 5)
    there = HOME + np.outer(times / 0.4, np.radians([20.0, 0, 0, 0, 0, 0]))
    start = time.monotonic()
    robot.follow_trajectory(times, there)
    fast = time.monotonic() - start
    robot.set_override(50)
    start = time.monotonic()
    robot.follow_trajectory(times, there[::-1])
    slow = time.monotonic() - start
    robot.set_override(100)
    assert 0.4 <= fast < 0.8 and 0.8 <= slow < 1.4, (fast, slow)


def test_enable_refuses_a_controller_not_in_ext_mode(tmp_path):
    settings = EmulatorSettings(ports=(0, 0, 0), camera=False, hrss_mode=hp.HrssMode.AUT)
    emu = Emulator(full_speed_config(), settings)
    with emu, HRSSRobot.from_config("127.0.0.1", full_speed_config(), emu.ports) as robot:
        with pytest.raises(NotReadyError, match="HRSS mode AUT \\(1\\), not EXT \\(3\\)"):
            robot.enable()
        assert not robot.client.servo_on()
        with pytest.raises(NotReadyError):
            robot.follow_trajectory(np.array([1.0]), (robot.joint_positions() + 0.1)[None, :])


def test_gripper_closes_to_its_stop_on_nothing_and_opens_fully(robot):
    assert robot.gripper_close(0.4) == pytest.approx(0.001, abs=0.0007)
    robot.gripper_open()
    assert robot.gripper_width() == pytest.approx(0.033, abs=0.0007)


def test_status_reports_modes_and_joints(robot):
    status = robot.status().as_dict()
    assert status["hrss_mode"] == "EXT" and status["operation_mode"] == "AUTO" and status["servo_on"]
    assert status["alarms"] == [] and status["motion_state"] == "IDLE"
    np.testing.assert_allclose(status["joints_deg"], np.degrees(robot.joint_positions()), atol=0.05)
    # The controller's tool pose (MuJoCo's tool0 site) agrees with the twin's Pinocchio FK.
    fk = robot.safety.kinematics.fk(np.radians(status["joints_deg"]), frame="tool0")
    reported = status["tool0_controller"]
    np.testing.assert_allclose(reported["xyz_mm"], fk[:3, 3] * 1000, atol=0.5)
    reported_rotation = xyzabc_to_matrix(reported["xyz_mm"], reported["abc_deg"])[:3, :3]
    np.testing.assert_allclose(reported_rotation, fk[:3, :3], atol=2e-3)


def test_operator_rights_fall_back_to_the_second_permission_level(tmp_path):
    settings = EmulatorSettings(
        ports=(0, 0, 0), camera=False, operator_level=1, log_path=tmp_path / "log.jsonl"
    )
    with Emulator(full_speed_config(), settings) as emu:
        with HRSSRobot.from_config("127.0.0.1", full_speed_config(), emu.ports) as robot:
            robot.enable()
            assert robot.client.servo_on()
        sent = [(r["name"], r["args"]["p"][:1], r["result"]) for r in emu.log_records()]
        sent = [s for s in sent if s[0] in ("GET_PERMISSIONS", "SET_ROBOT_MODE")]
        assert sent == [
            ("GET_PERMISSIONS", [], 0),  # level 0, the library's choice (a zero word is trimmed)
            ("SET_ROBOT_MODE", [1], 4000),  # an observer may not
            ("GET_PERMISSIONS", [1], 0),
            ("SET_ROBOT_MODE", [1], 0),
        ]


def test_gripper_speed_sets_how_long_a_stroke_takes(robot):
    robot.gripper_open()
    durations = {}
    for speed in (40, 10):
        gripper = XEG32Gripper(robot.client, GripperSettings(speed_mm_s=speed))
        start = time.monotonic()
        gripper.close(1.0)
        durations[speed] = time.monotonic() - start
        robot.gripper_open()  # at the default 40 mm/s
    # 16 mm of travel per jaw: 0.4 s at 40 mm/s, 1.6 s at 10 mm/s (plus settling either way).
    assert 1.0 < durations[10] < 2.3 and durations[40] < 0.8, durations
    with pytest.raises(ControllerError, match="bad parameter"):
        robot.client.gripper_command(hp.GripperAction.CLOSE, 100, 200)


def test_spline_times_from_the_stream_start_keep_the_planned_timing(tmp_path):
    assumptions = hp.ProtocolAssumptions(spline_time_is_segment=False)
    settings = EmulatorSettings(ports=(0, 0, 0), camera=False, assumptions=assumptions)
    with (
        Emulator(full_speed_config(), settings) as emu,
        HRSSRobot.from_config(
            "127.0.0.1",
            full_speed_config(),
            emu.ports,
            override_pct=100,
            client=ClientSettings(assumptions=assumptions),
        ) as robot,
    ):
        robot.enable()
        q0 = robot.joint_positions()
        times = np.linspace(0.0, 0.8, 9)
        positions = q0 - np.outer(times / 0.8, np.radians([20.0, 0, 0, 0, 0, 0]))
        start = time.monotonic()
        robot.follow_trajectory(times, positions)
        assert 0.8 <= time.monotonic() - start < 1.3
        np.testing.assert_allclose(robot.joint_positions(), positions[-1], atol=np.radians(0.25))


def test_ptp_streaming_follows_the_trajectory_in_about_its_planned_time(emulator):
    with HRSSRobot.from_config(
        "127.0.0.1", full_speed_config(), emulator.ports, override_pct=100, trajectory_command="ptp"
    ) as robot:
        robot.enable()
        go_home(robot)
        seen = len(emulator.log_records())
        times = np.linspace(0.0, 0.8, 9)
        positions = HOME + np.outer(times / 0.8, np.radians([30.0, -10.0, 10.0, 0.0, 0.0, 40.0]))
        start = time.monotonic()
        robot.follow_trajectory(times, positions)
        elapsed = time.monotonic() - start
        sent = motion_records(emulator, seen)
        assert [r["name"] for r in sent] == ["PTP_JOINT_WITH_VELOCITY"] * 8
        assert all(r["args"]["smoothing"] and 0 < r["args"]["ratio_pct"] < 100 for r in sent)
        np.testing.assert_allclose(
            [r["args"]["joints_deg"] for r in sent], np.degrees(positions[1:]), atol=1e-3
        )
        assert 0.8 <= elapsed < 1.6, elapsed
        np.testing.assert_allclose(robot.joint_positions(), positions[-1], atol=np.radians(0.25))
