"""The emulator behaves like a controller: it refuses motion unless EXT + Auto + servo on, honours
the override ratio, moves its MuJoCo arm through physics, stops on alarms and on disconnect, and
logs every command it receives."""

import json
import time

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.real import hrss_protocol as hp
from twin.real.emulator import Emulator, EmulatorSettings, Fault
from twin.real.hrss_client import ClientSettings, ControllerError, HRSSClient

HOME_DEG = np.array([0.0, 0.0, 0.0, 0.0, -90.0, 0.0])


def start_emulator(tmp_path, **settings) -> Emulator:
    defaults = dict(ports=(0, 0, 0), camera=False, log_path=tmp_path / "commands.jsonl", event_period_s=0.1)
    return Emulator(load_cell_config(), EmulatorSettings(**{**defaults, **settings})).start()


@pytest.fixture
def emulator(tmp_path):
    emu = start_emulator(tmp_path)
    yield emu
    emu.stop()


def connect(emu: Emulator) -> HRSSClient:
    client = HRSSClient("127.0.0.1", emu.ports)
    client.connect()
    return client


def enable(client: HRSSClient, override: int = 100) -> None:
    client.set_operation_mode(hp.OperationMode.AUTO)
    client.set_ptp_speed(100)
    client.set_override(override)
    client.set_servo(True)
    time.sleep(0.15)


def timed_ptp(client: HRSSClient, target_deg, timeout_s: float = 10.0) -> float:
    """Seconds from sending a PTP to the controller reporting idle at the target."""
    start = time.monotonic()
    client.ptp_joint_with_velocity(target_deg, 100, 0.2)
    seen_running = False
    while time.monotonic() - start < timeout_s:
        state = client.motion_state()
        seen_running |= state == hp.MotionState.RUNNING
        if state == hp.MotionState.IDLE and seen_running:
            return time.monotonic() - start
        time.sleep(0.005)
    raise AssertionError("motion never finished")


def test_motion_refused_without_ext_mode(tmp_path):
    emu = start_emulator(tmp_path, hrss_mode=hp.HrssMode.AUT)
    try:
        client = connect(emu)
        enable(client)
        before = client.joints_deg()
        with pytest.raises(ControllerError, match="4000") as refused:
            client.ptp_joint_with_velocity(before + 10, 100, 0.2)
        assert refused.value.result == hp.Result.NOT_ALLOWED_IN_MODE
        time.sleep(0.2)
        np.testing.assert_allclose(client.joints_deg(), before, atol=0.01)
        client.close()
    finally:
        emu.stop()


def test_motion_refused_while_servo_off_and_while_servo_settles(emulator):
    client = connect(emulator)
    client.set_operation_mode(hp.OperationMode.AUTO)
    client.set_override(100)  # switching to Auto left it at 10 %
    before = client.joints_deg()
    with pytest.raises(ControllerError, match="servo is off"):
        client.spline_point(before + 5, 0.5)
    client.set_servo(True)
    with pytest.raises(ControllerError, match="4001"):  # HRSDK: wait ~100 ms after servo on
        client.spline_point(before + 5, 0.5)
    time.sleep(0.15)
    client.spline_point(before + 5, 0.3)
    time.sleep(0.8)
    np.testing.assert_allclose(client.joints_deg(), before + 5, atol=0.1)
    results = [(r["name"], r["result"]) for r in emulator.log_records() if r["name"] == "LINEAR_SPLINE_POINT"]
    assert results == [
        ("LINEAR_SPLINE_POINT", 4001),
        ("LINEAR_SPLINE_POINT", 4001),
        ("LINEAR_SPLINE_POINT", 0),
    ]
    client.close()


def test_arm_reaches_ptp_target_through_physics_and_reports_states(emulator):
    client = connect(emulator)
    enable(client)
    client.ptp_joint_with_velocity(HOME_DEG, 100, 0.2)
    while client.motion_state() != hp.MotionState.IDLE:
        time.sleep(0.01)
    target = HOME_DEG + [15.0, -10.0, 12.0, 5.0, 10.0, 30.0]
    timed_ptp(client, target)
    measured = client.joints_deg()
    np.testing.assert_allclose(measured, target, atol=0.1)
    # MuJoCo, not a copy of the setpoint: the measured joints carry a small tracking error.
    assert np.max(np.abs(measured - target)) > 1e-4
    client.close()


def test_override_ratio_scales_motion_time(emulator):
    client = connect(emulator)
    enable(client, override=100)
    a, b = HOME_DEG + [-20.0, 0, 10, 0, 0, 0], HOME_DEG + [20.0, 0, -10, 0, 0, 0]
    timed_ptp(client, a)
    fast = timed_ptp(client, b)
    client.set_override(40)
    slow = timed_ptp(client, a)
    assert slow / fast == pytest.approx(100 / 40, rel=0.25), (fast, slow)
    client.close()


def test_switching_operation_mode_resets_override_to_ten_percent(emulator):
    client = connect(emulator)
    client.set_operation_mode(hp.OperationMode.AUTO)
    client.set_override(80)
    client.set_operation_mode(hp.OperationMode.MANUAL)
    assert client.override() == 10
    with pytest.raises(ControllerError, match="not allowed in the current mode"):
        client.set_ptp_speed(50)
    client.close()


def test_alarm_stops_motion_turns_servo_off_and_blocks_motion_until_reset(emulator):
    client = connect(emulator)
    enable(client)
    start = client.joints_deg()
    target = start + [60.0, 0, 0, 0, 0, 0]
    emulator.inject(Fault("alarm", in_motion_s=0.15, value=0x123456))
    client.spline_point(target, 2.0)
    time.sleep(0.6)
    assert [a.text for a in client.alarms()] == ["Err12-34-56"]
    assert not client.servo_on()
    stopped = client.joints_deg()
    time.sleep(0.2)
    np.testing.assert_allclose(client.joints_deg(), stopped, atol=0.05)
    assert abs(stopped[0] - target[0]) > 20
    with pytest.raises(ControllerError):
        client.set_servo(True)
    client.clear_alarms()
    assert client.alarms() == []
    client.set_servo(True)
    time.sleep(0.15)
    client.spline_point(stopped, 0.1)
    client.close()


def test_disconnect_mid_motion_stops_the_arm(emulator):
    client = connect(emulator)
    enable(client)
    target = client.joints_deg() + [60.0, 0, 0, 0, 0, 0]
    client.spline_point(target, 2.0)
    time.sleep(0.3)
    client.close()
    time.sleep(0.3)
    stopped = emulator.cell.measured_joints()
    time.sleep(0.3)
    np.testing.assert_allclose(emulator.cell.measured_joints(), stopped, atol=1e-3)
    assert abs(np.degrees(stopped[0]) - target[0]) > 20
    assert not emulator.controller.queue.busy


def test_bad_parameters_are_refused(emulator):
    client = connect(emulator)
    enable(client)
    beyond = HOME_DEG + [0, 120.0, 0, 0, 0, 0]  # J2 limit is +85 deg
    with pytest.raises(ControllerError, match="2004"):
        client.ptp_joint_with_velocity(beyond, 100, 0.2)
    with pytest.raises(ControllerError, match="2004"):
        client.command(hp.CommandId.SET_OVERRIDE_RATIO, [101])
    with pytest.raises(ControllerError, match="9999"):
        client.command(0x0BAD)
    client.close()


def test_event_port_carries_status_frames(emulator):
    events = emulator.settings.log_path.parent / "events.jsonl"
    client = HRSSClient("127.0.0.1", emulator.ports, ClientSettings(event_log=events))
    client.connect()
    time.sleep(0.35)
    client.close()
    raw = b"".join(bytes.fromhex(json.loads(line)["hex"]) for line in events.read_text().splitlines())
    reply = hp.decode_reply(raw[: hp.FRAME_SIZE])
    assert (reply.cmd_id, reply.result) == (0, 4702)
    text = hp.words_ascii(reply.data[1 : 1 + reply.data[0]])
    assert "hrss_mode=3" in text and "joint=90.000" in text


def test_busy_port_is_a_clear_error_and_leaves_nothing_running():
    import socket

    from twin.errors import TwinError

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        emu = Emulator(load_cell_config(), EmulatorSettings(ports=(0, port, 0), camera=False))
        with pytest.raises(TwinError, match=f"cannot listen on 127.0.0.1:{port}"):
            emu.start()
    assert not emu.running


def test_alarm_length_unit_follows_the_assumption_on_both_sides(tmp_path):
    assumptions = hp.ProtocolAssumptions(alarm_length_per_record=8)  # data[0] in bytes, not words
    emu = start_emulator(tmp_path, assumptions=assumptions, faults=(Fault("alarm", value=0x010203),))
    try:
        client = HRSSClient("127.0.0.1", emu.ports, ClientSettings(assumptions=assumptions))
        client.connect()
        assert client.request(hp.CommandId.GET_ERROR_CODE).data[0] == 8
        assert [a.text for a in client.alarms()] == ["Err01-02-03"]
        client.close()
    finally:
        emu.stop()
