"""The emulator's camera stream: real renders of its own cell (camera slightly off the configured
pose), delivered over loopback as a Camera; a frozen or vanished stream raises."""

import time

import mujoco
import numpy as np
import pytest

import twin.real.emulator.server as server_module
from twin.config import load_cell_config
from twin.perception import make_heightmaps
from twin.real.emulator import CellDifferences, Emulator, EmulatorSettings, Fault
from twin.real.emulator_camera import EmulatorCamera
from twin.real.realsense import CameraUnavailableError


@pytest.fixture(scope="module")
def emulator():
    differences = CellDifferences(camera_shift_m=(0.004, -0.003, 0.002), camera_tilt_deg=(0.4, -0.3, 0.5))
    settings = EmulatorSettings(
        ports=(0, 0, 0), camera_port=0, scenario="static-easy", differences=differences
    )
    emu = Emulator(load_cell_config(), settings).start()
    yield emu
    emu.stop()


def test_frames_are_renders_of_the_emulated_cell(emulator):
    config = load_cell_config()
    camera = EmulatorCamera("127.0.0.1", emulator.camera_port)
    first, second = camera.read(), camera.read()
    camera.close()
    assert first.rgb.shape == (480, 640, 3) and first.depth.shape == (480, 640)
    assert first.intrinsics == config.camera.intrinsics
    assert second.timestamp > first.timestamp
    table_depth = np.median(first.depth[first.depth > 0])
    assert table_depth == pytest.approx(0.60, abs=0.02)  # camera 0.60 m above the table
    assert not np.array_equal(first.depth, second.depth)  # D415 noise: every frame differs
    heightmaps = make_heightmaps(first, config.camera.pose, config.workspace.bounds)
    assert np.count_nonzero(heightmaps.depth > 0.01) > 200  # the four objects stand out of the table


def test_camera_sits_off_the_pose_the_twin_is_configured_with(emulator):
    configured = load_cell_config().camera.pose
    true_pose = emulator.cell.world.camera_pose
    np.testing.assert_allclose(true_pose[:3, 3] - configured[:3, 3], [0.004, -0.003, 0.002], atol=1e-6)
    angle = np.degrees(np.arccos((np.trace(configured[:3, :3].T @ true_pose[:3, :3]) - 1) / 2))
    assert 0.3 < angle < 1.0


def test_frozen_camera_raises_within_a_second(emulator):
    camera = EmulatorCamera("127.0.0.1", emulator.camera_port, stale_after_s=0.5)
    camera.read()
    emulator.inject(Fault("freeze-camera"))
    start = time.monotonic()
    with pytest.raises(CameraUnavailableError, match="frozen"):
        while time.monotonic() - start < 2.0:
            camera.read()
            time.sleep(0.05)
    assert time.monotonic() - start < 1.0
    emulator.faults.clear()
    camera.close()


def test_no_stream_is_a_clear_error():
    with pytest.raises(CameraUnavailableError, match="no emulator camera at 127.0.0.1:1"):
        EmulatorCamera("127.0.0.1", 1).read()


def test_the_renderer_is_built_before_any_port_opens(monkeypatch):
    """Building MuJoCo's GL context holds the GIL for 60-460 ms; done at a client's first camera
    request it starved the command threads past the driver's 0.4 s reply timeout."""
    events: list[tuple[str, float]] = []
    build_context, listen = mujoco.MjrContext, server_module._listen

    def recorded_context(*args):
        events.append(("gl", time.monotonic()))
        return build_context(*args)

    def recorded_listen(host, port):
        events.append(("listen", time.monotonic()))
        return listen(host, port)

    monkeypatch.setattr(mujoco, "MjrContext", recorded_context)
    monkeypatch.setattr(server_module, "_listen", recorded_listen)
    settings = EmulatorSettings(ports=(0, 0, 0), camera_port=0, scenario="static-easy")
    with Emulator(load_cell_config(), settings) as emulator:
        started = time.monotonic()
        camera = EmulatorCamera("127.0.0.1", emulator.camera_port)
        camera.read()
        camera.close()
    assert [name for name, _ in events] == ["gl"] + ["listen"] * 4
    assert events[0][1] < started
