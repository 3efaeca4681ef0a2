"""The Rerun recording, read back with Rerun's own tools (rerun.chunk.RrdReader, `rerun rrd verify`):
it holds the expected entities on a `step` timeline of the right length, the Q tensors have all 16
rotations, the blueprint is inside; `twin view` serves Rerun's web viewer for it on loopback only,
and the live `--viewer rerun` server comes up on loopback and goes away on close."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from rerun.chunk import RrdReader
from tools.synthetic import SyntheticRun

from twin.config import load_cell_config
from twin.errors import TwinError
from twin.events import EventBus, OutcomeEvent
from twin.sim.world import SimWorld
from twin.types import Outcome, Primitive
from viewer.rerun_recorder import RerunSink
from viewer.rerun_server import RERUN_BINARY
from viewer.sink import free_port

STEPS = 3
EXPECTED_STEP_ENTITIES = [
    "/world/camera", "/world/camera/rgb", "/world/camera/depth", "/heightmaps/color", "/heightmaps/depth",
    "/heightmaps/masks", "/heightmaps/color/chosen", "/qmaps/grasp/rotations", "/qmaps/grasp/max",
    "/qmaps/push/rotations", "/qmaps/push/max", "/world/primitive", "/metrics/reward", "/metrics/q_value",
    "/metrics/epsilon", "/metrics/loss", "/log/outcomes",
]
ROBOT_LINKS = [f"/world/twin/robot/link_{i}" for i in range(1, 7)]


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    config = load_cell_config()
    world = SimWorld(config, seed=2)
    world.reset("static-easy", seed=2)
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    bus = EventBus()
    sink = RerunSink(bus, config, world, path=path, properties={"seed": 2, "scenario": "static-easy"},
                     announce=False)
    sink.start()
    SyntheticRun(world, bus, seed=2, motion_time=0.3).run(STEPS)
    assert not path.exists()  # written atomically: only complete files appear
    sink.close()
    assert sink.dropped == 0
    return path


def _index(path: Path) -> dict[str, dict]:
    """entity path -> {"steps": set of step values, "components": set, "chunks": [record batches]}."""
    index: dict[str, dict] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entry = index.setdefault(chunk.entity_path, {"steps": set(), "components": set(), "chunks": []})
        entry["components"].update(name for name in batch.column_names if ":" in name)
        entry["chunks"].append(batch)
        if "step" in batch.column_names:
            entry["steps"].update(batch.column("step").to_pylist())
    return index


def test_the_recording_has_every_stream_on_the_step_timeline(recording):
    index = _index(recording)
    for entity in EXPECTED_STEP_ENTITIES:
        assert entity in index, f"{entity} missing from the recording"
    for entity in ("/world/camera/rgb", "/qmaps/grasp/rotations", "/metrics/reward"):
        assert index[entity]["steps"] == set(range(STEPS)), entity
    assert "Pinhole:image_from_camera" in index["/world/camera"]["components"]
    for link in ROBOT_LINKS:  # the arm's transforms move during each step
        assert len(index[link]["steps"]) >= 2 and "Transform3D:translation" in index[link]["components"]
        assert "Mesh3D:vertex_positions" in index[f"{link}/mesh"]["components"]
    tensor_chunk = index["/qmaps/grasp/rotations"]["chunks"][0]
    tensor = tensor_chunk.column("Tensor:data")[0].as_py()[0]
    assert tensor["shape"] == [16, 224, 224] and tensor["names"] == ["rotation", "row", "col"]
    assert {"q_min", "q_max"} <= {name.split(":")[-1] for name in tensor_chunk.column_names}
    # the primitive (point, direction, jaws) and each chosen marker (point, angle) are one entity each
    assert {"Points3D:positions", "Arrows3D:vectors"} <= index["/world/primitive"]["components"]
    assert {"Points2D:positions", "Arrows2D:vectors"} <= index["/heightmaps/color/chosen"]["components"]
    assert RrdReader(recording).blueprints(), "no blueprint in the recording"
    assert "/run/info" in index  # the run's settings (seed, scenario) travel with it


def test_rerun_verifies_the_recording(recording):
    result = subprocess.run([str(RERUN_BINARY), "rrd", "verify", str(recording)], capture_output=True,
                            text=True, timeout=60, env=dict(os.environ, RUST_LOG="warn"))
    assert result.returncode == 0, result.stderr[-2000:]


def _wait_listening(port: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


def _outside_address() -> str | None:
    """This machine's address on its default route (not loopback), if it has one."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(("10.255.255.255", 1))
            address = probe.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


def _refused(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return False
    except OSError:
        return True


def test_twin_view_serves_the_web_viewer_on_loopback_only(recording):
    port = free_port()
    command = [sys.executable, "-m", "twin.cli", "view", str(recording), "--port", str(port)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_listening(port)
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
        assert "re_viewer" in page
        wasm = urllib.request.urlopen(f"http://127.0.0.1:{port}/re_viewer_bg.wasm", timeout=30).read(4)
        assert wasm == b"\0asm"  # the viewer itself, served from the wheel
        outside = _outside_address()
        if outside is not None:
            assert _refused(outside, port), "the web viewer listens beyond loopback"
    finally:
        process.send_signal(signal.SIGTERM)
        out, _ = process.communicate(timeout=20)
    assert process.returncode == 0
    assert f"http://127.0.0.1:{port}/?url=rerun" in out
    assert _refused("127.0.0.1", port), "the web viewer outlived `twin view`"


def test_twin_view_rejects_what_is_not_a_recording(tmp_path):
    bad = tmp_path / "notes.rrd"
    bad.write_text("not a recording")
    command = [sys.executable, "-m", "twin.cli", "view", str(bad)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.startswith(f"twin view: error: recording {bad} is not a Rerun .rrd file")
    assert result.stderr.count("\n") == 1


def test_the_live_rerun_viewer_listens_on_loopback_and_stops_on_close():
    config = load_cell_config()
    port = free_port()
    bus = EventBus()
    sink = RerunSink(bus, config, None, live=("127.0.0.1", port), announce=False)
    sink.start()
    try:
        _wait_listening(port)
        assert "re_viewer" in urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
        _wait_listening(sink.recorder.server.grpc_port)
    finally:
        sink.close()
    assert _refused("127.0.0.1", port) and not sink.recorder.server.running


def test_a_recording_into_a_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(TwinError, match="folder .* does not exist"):
        RerunSink(EventBus(), load_cell_config(), None, path=tmp_path / "nope" / "run.rrd", announce=False)
    with pytest.raises(TwinError, match="expected a file name ending in .rrd"):
        RerunSink(EventBus(), load_cell_config(), None, path=tmp_path / "run.txt", announce=False)
    assert np.all([not p.name.endswith(".partial") for p in tmp_path.iterdir()])


def test_a_new_scene_logs_its_objects_meshes_and_not_the_robots_again(tmp_path):
    from viewer.rerun_recorder import RerunRecorder

    config = load_cell_config()
    world = SimWorld(config, seed=3)
    world.reset("static-easy", seed=3)
    path = tmp_path / "scenes.rrd"
    recorder = RerunRecorder(config, world.model, path=path)
    world.reset("static-hard", seed=4)  # recompiles: more objects
    grasp = Primitive("grasp", (0.0, 0.42, -0.35), 0.0)
    recorder.log(OutcomeEvent(5, 0, Outcome(grasp, success=True, reward=1.0)))  # now at step 5
    recorder.set_model(world.model, np.array(world.data.qpos))
    recorder.close()
    index = _index(path)
    for name in world.object_names:  # each object of the second scene, logged at its step
        assert 5 in index[f"/world/twin/objects/{name}/mesh"]["steps"], name
    for link in ROBOT_LINKS:  # the robot's meshes were logged once, static
        assert not index[f"{link}/mesh"]["steps"], link
