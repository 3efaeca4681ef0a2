"""Every injected fault ends the driver's call within a second with a clear error, the arm stops, and
a dead link never reads as joints (let alone all-zero joints)."""

import contextlib
import os
import signal
import threading
import time

import numpy as np
import pytest
from helpers import full_speed_config

from twin.errors import TwinError
from twin.real.emulator import Emulator, EmulatorSettings, Fault
from twin.real.hrss_client import (
    AlarmError,
    ClientSettings,
    HRSSClient,
    HRSSError,
    LinkError,
    StaleStateError,
)
from twin.real.hrss_protocol import ProtocolAssumptions
from twin.real.hrss_robot import HRSSRobot


@pytest.fixture(scope="module")
def emulator(tmp_path_factory):
    log = tmp_path_factory.mktemp("emulator") / "commands.jsonl"
    emu = Emulator(full_speed_config(), EmulatorSettings(ports=(0, 0, 0), camera=False, log_path=log)).start()
    yield emu
    emu.stop()


@pytest.fixture
def robot(emulator):
    emulator.faults.clear()
    robot = HRSSRobot.from_config("127.0.0.1", full_speed_config(), emulator.ports, override_pct=100)
    robot.connect()
    robot.enable()
    yield robot
    robot.close()
    emulator.faults.clear()


def long_swing(robot: HRSSRobot) -> tuple[np.ndarray, np.ndarray]:
    """A 2 s trajectory swinging J1 by 40 deg (safe everywhere), 21 points from the measured joints."""
    q0 = robot.joint_positions()
    times = np.linspace(0.1, 2.0, 20)
    swing = np.radians(40.0) * (1 if q0[0] < 0.5 else -1)
    positions = q0 + np.outer(times / times[-1], [swing, 0, 0, 0, 0, 0])
    return times, positions


def assert_arm_stopped_short(emulator: Emulator, target: np.ndarray) -> None:
    time.sleep(0.3)
    first = emulator.cell.measured_joints()
    time.sleep(0.3)
    np.testing.assert_allclose(emulator.cell.measured_joints(), first, atol=np.radians(0.05))
    assert abs(first[0] - target[0]) > np.radians(5), "the arm went on to its target"
    assert not emulator.controller.queue.busy


@pytest.mark.parametrize(
    "fault, message",
    [
        (Fault("drop", in_motion_s=0.3), "closed the connection|link is down"),
        (Fault("delay", in_motion_s=0.3, value=2.0), "timed out|link is down"),
        (Fault("stop", in_motion_s=0.3), "timed out|link is down"),
        (Fault("garbage", in_motion_s=0.3), "garbled|link is down"),
        (Fault("short", in_motion_s=0.3, value=200), "200 of 500 bytes|link is down"),
    ],
    ids=lambda v: v.kind if isinstance(v, Fault) else "",
)
def test_link_fault_mid_motion_raises_within_a_second_and_stops_the_arm(emulator, robot, fault, message):
    times, positions = long_swing(robot)
    emulator.inject(fault)
    with pytest.raises(LinkError, match=message):
        robot.follow_trajectory(times, positions)
    raised = time.monotonic()
    assert raised - emulator.faults.fired_at[fault.kind] < 1.0
    assert_arm_stopped_short(emulator, positions[-1])
    with pytest.raises(LinkError):  # the dead link never reads as joints
        robot.joint_positions()
    with pytest.raises(LinkError):
        robot.client.joints_deg()


def test_replies_slower_than_usual_but_within_the_timeout_are_fine(emulator, robot):
    q0 = robot.joint_positions()
    target = q0 + np.radians([5.0, 0, 0, 0, 0, 0]) * (1 if q0[0] < 0.5 else -1)
    # a 30 ms round trip: slow, well within the 0.4 s timeout; and a poll cycle of a few of them stays
    # within the 0.25 s joint age limit on a loaded machine (at 50 ms a loaded CI run saw 0.27 s)
    emulator.inject(Fault("delay", value=0.03))
    robot.follow_trajectory(np.array([0.3]), target[None, :])
    np.testing.assert_allclose(robot.joint_positions(), target, atol=np.radians(0.25))
    assert robot.client.alive


def test_a_poll_over_the_joint_age_limit_but_within_the_reply_timeout_waits_instead_of_failing(emulator):
    """Replies 0.5 s late (within this client's 1.5 s reply timeout): between two polls the newest
    reading grows older than the 0.25 s limit, as on a loaded machine; a reading that may wait for
    the poll in flight gets it, one that may not calls the slow link stale."""
    emulator.faults.clear()
    client = HRSSClient("127.0.0.1", emulator.ports, ClientSettings(reply_timeout_s=1.5))
    client.connect()
    try:
        client.start_joint_polling(200.0)
        client.latest_joints(0.25, wait_s=1.5)
        emulator.inject(Fault("delay", value=0.5))
        stale = 0
        for _ in range(5):
            started = time.monotonic()
            q = client.latest_joints(0.25, wait_s=1.5)
            assert q.shape == (6,) and time.monotonic() - started < 1.5
            time.sleep(0.3)  # the next reply is ~0.5 s after the last
            with contextlib.suppress(StaleStateError):
                client.latest_joints(0.25)
                continue
            stale += 1
        assert stale >= 1
        assert client.alive
    finally:
        emulator.faults.clear()
        client.close()


def test_alarm_mid_motion_raises_alarm_error_with_its_code(emulator, robot):
    times, positions = long_swing(robot)
    emulator.inject(Fault("alarm", in_motion_s=0.3, value=0x0A0B0C))
    with pytest.raises(AlarmError, match="Err0a-0b-0c") as error:
        robot.follow_trajectory(times, positions)
    assert time.monotonic() - emulator.faults.fired_at["alarm"] < 1.0
    assert error.value.alarms[0].code == 0x0A0B0C
    assert_arm_stopped_short(emulator, positions[-1])
    robot.client.clear_alarms()


def test_stop_from_another_thread_aborts_within_half_a_second(emulator, robot):
    times, positions = long_swing(robot)
    timer = threading.Timer(0.4, robot.stop)
    timer.start()
    start = time.monotonic()
    with pytest.raises(HRSSError, match="stopped on request"):
        robot.follow_trajectory(times, positions)
    assert time.monotonic() - start < 0.4 + 0.5
    assert_arm_stopped_short(emulator, positions[-1])
    names = [r["name"] for r in emulator.log_records()]
    assert "MOTION_ABORT" in names


def test_ctrl_c_during_motion_aborts_it(emulator, robot):
    times, positions = long_swing(robot)
    seen = len(emulator.log_records())
    # Ctrl-C itself: a real SIGINT, which also wakes a main thread blocked in a wait
    # (_thread.interrupt_main only sets a flag that a blocked wait does not see)
    timer = threading.Timer(0.4, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        robot.follow_trajectory(times, positions)
    assert_arm_stopped_short(emulator, positions[-1])
    assert "MOTION_ABORT" in [r["name"] for r in emulator.log_records()[seen:]]


def test_dropped_idle_link_raises_instead_of_reading_zeros_and_tells_once(emulator, robot):
    reasons = []
    robot.client.on_failure(reasons.append)
    assert np.any(robot.joint_positions() != 0)
    emulator.drop_connections()
    time.sleep(0.1)
    with pytest.raises(LinkError):
        robot.joint_positions()
    with pytest.raises(LinkError):
        robot.client.motion_state()
    assert len(reasons) == 1 and "closed the connection" in reasons[0]


def test_fault_specs_parse_from_the_command_line_form():
    assert Fault.parse("delay=2@motion+0.3") == Fault("delay", in_motion_s=0.3, value=2.0)
    assert Fault.parse("garbage@40") == Fault("garbage", after_commands=40)
    assert Fault.parse("alarm=0x0a0b0c") == Fault("alarm", value=float(0x0A0B0C))
    with pytest.raises(TwinError, match="expected KIND"):
        Fault.parse("delay=soon")


def test_silent_controller_fails_connect_within_the_reply_timeout(emulator):
    emulator.inject(Fault("stop"))
    client = HRSSClient("127.0.0.1", emulator.ports)
    client.connect()
    start = time.monotonic()
    with pytest.raises(LinkError, match="GET_PERMISSIONS: reply timed out: 0 of 500 bytes"):
        client.get_permissions()
    assert time.monotonic() - start < 1.0
    client.close()
    emulator.faults.clear()


def test_no_controller_is_a_clear_connect_error():
    with pytest.raises(LinkError, match=r"cannot connect to the controller at 127\.0\.0\.1:1: "):
        HRSSClient("127.0.0.1", (1, 2, 3)).connect()


def test_failure_callback_may_stop_the_robot_from_the_sending_thread(emulator, robot):
    """twin run registers robot.stop as the link-failure callback: it must not deadlock when the
    failure is found while a spline point is being sent."""
    robot.client.on_failure(lambda reason: robot.stop())
    q0 = robot.joint_positions()
    times = np.arange(1, 401) * 0.01  # 400 points: the fault lands while they are being sent
    swing = np.radians(20.0) * (1 if q0[0] < 0.5 else -1)
    positions = q0 + np.outer(times / times[-1], [swing, 0, 0, 0, 0, 0])
    emulator.inject(Fault("garbage", in_motion_s=0.0))
    outcome = []

    def move() -> None:
        try:
            robot.follow_trajectory(times, positions)
        except LinkError as error:
            outcome.append(error)

    worker = threading.Thread(target=move, daemon=True)
    worker.start()
    worker.join(timeout=3.0)
    assert not worker.is_alive(), "deadlocked"
    assert outcome and ("garbled" in str(outcome[0]) or "link is down" in str(outcome[0]))


def test_shorter_replies_are_read_when_the_assumption_says_so(emulator):
    emulator.faults.clear()
    emulator.inject(Fault("short", value=64))
    settings = ClientSettings(assumptions=ProtocolAssumptions(reply_size=64))
    client = HRSSClient("127.0.0.1", emulator.ports, settings)
    client.connect()
    assert client.hrss_mode() == 3
    assert np.any(client.joints_deg() != 0)
    client.close()
    emulator.faults.clear()


def test_connect_retries_until_a_late_controller_listens():
    import socket

    probes = [socket.socket() for _ in range(3)]
    for probe in probes:  # three ports that are free now
        probe.bind(("127.0.0.1", 0))
    ports = tuple(probe.getsockname()[1] for probe in probes)
    for probe in probes:
        probe.close()
    late = Emulator(full_speed_config(), EmulatorSettings(ports=ports, camera=False))
    timer = threading.Timer(0.5, late.start)
    timer.start()
    client = HRSSClient("127.0.0.1", ports, ClientSettings(connect_attempts=10, connect_retry_s=0.2))
    try:
        client.connect()
        assert client.hrss_mode() == 3
        client.close()
    finally:
        timer.join()
        late.stop()
    with pytest.raises(LinkError, match="after 2 tries"):
        HRSSClient("127.0.0.1", (1, 2, 3), ClientSettings(connect_attempts=2, connect_retry_s=0.01)).connect()
