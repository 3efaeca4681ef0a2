"""The HRSDK backend's ctypes binding, against a small C stand-in for libHRSDK.so built here with the
system compiler (HIWIN's library is proprietary and never part of the project)."""

import ctypes
import ctypes.util
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.errors import SafetyError

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")

FAKE_SOURCE = Path(__file__).parent / "fakes" / "fake_hrsdk.c"


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hrsdk") / "libHRSDK.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(out), str(FAKE_SOURCE)], check=True)
    return out


def _fresh(library: Path, tmp_path: Path) -> tuple[Path, ctypes.CDLL]:
    """A private copy of the library, so each test starts from the stand-in's initial state."""
    copy = tmp_path / "libHRSDK.so"
    shutil.copy(library, copy)
    handle = ctypes.CDLL(str(copy))
    handle.fake_set_object.argtypes = [ctypes.c_double]
    return copy, handle


@pytest.fixture
def safety():
    from twin.kinematics import Kinematics
    from twin.safety import SafetyLimits

    config = load_cell_config()
    return SafetyLimits.from_config(config, Kinematics(config.robot.tcp_offset))


def _robot(path, safety, **kwargs):
    from twin.real.hrsdk import HRSDKRobot

    return HRSDKRobot(path, "127.0.0.1", safety, max_override_pct=20, **kwargs)


def test_reads_joints_in_radians_and_caps_the_override(library, tmp_path, safety):
    path, state = _fresh(library, tmp_path)
    robot = _robot(path, safety)
    np.testing.assert_allclose(robot.joint_positions(), np.radians([0, 0, 0, 0, -90, 0]))
    assert state.fake_override() == 20


def test_a_safe_move_is_sent_and_waits_until_idle(library, tmp_path, safety):
    path, state = _fresh(library, tmp_path)
    robot = _robot(path, safety)
    goal = np.radians([10.0, 5.0, 5.0, 0.0, -80.0, 0.0])
    robot.follow_trajectory(np.array([2.0]), goal[None, :])
    assert state.fake_ptp_calls() == 1
    np.testing.assert_allclose(robot.joint_positions(), goal, atol=1e-9)


def test_an_out_of_limit_move_never_reaches_the_library(library, tmp_path, safety):
    path, state = _fresh(library, tmp_path)
    robot = _robot(path, safety)
    beyond = np.radians([170.0, 0.0, 0.0, 0.0, -90.0, 0.0])  # J1 limit is 165 deg
    with pytest.raises(SafetyError, match="J1"):
        robot.follow_trajectory(np.array([5.0]), beyond[None, :])
    assert state.fake_ptp_calls() == 0


def test_refuses_to_start_outside_ext_mode_or_with_servo_off(library, tmp_path, safety):
    from twin.real.hrsdk import HRSDKError

    path, state = _fresh(library, tmp_path)
    state.fake_set(1, 1, 0)
    with pytest.raises(HRSDKError, match="not EXT"):
        _robot(path, safety)
    state.fake_set(3, 0, 0)
    with pytest.raises(HRSDKError, match="servo is off"):
        _robot(path, safety)


def test_an_alarm_stops_the_move_and_aborts(library, tmp_path, safety):
    from twin.real.hrsdk import HRSDKError

    path, state = _fresh(library, tmp_path)
    robot = _robot(path, safety)
    state.fake_set(3, 1, 0x10203)
    with pytest.raises(HRSDKError, match="0x10203"):
        robot.follow_trajectory(np.array([2.0]), np.radians([[5.0, 0, 0, 0, -90, 0]]))
    assert state.fake_ptp_calls() == 0


def test_gripper_width_comes_from_the_jaw_feedback(library, tmp_path, safety):
    path, state = _fresh(library, tmp_path)
    robot = _robot(path, safety, gripper=None)
    robot.gripper_open()
    assert robot.gripper_width() == pytest.approx(0.033)
    state.fake_set_object(22.0)
    assert robot.gripper_close(force=1.0) == pytest.approx(0.022)
    state.fake_set_object(0.0)
    assert robot.gripper_close(force=0.4) == pytest.approx(0.001)


def test_a_missing_or_foreign_library_is_a_clear_error(tmp_path, safety):
    from twin.real.hrsdk import HRSDKError

    with pytest.raises(HRSDKError, match="does not exist"):
        _robot(tmp_path / "libHRSDK.so", safety)
    libm = ctypes.util.find_library("m")
    if libm:
        with pytest.raises(HRSDKError, match="not an HRSDK library"):
            _robot(Path("/lib/x86_64-linux-gnu") / libm, safety)
