"""The viewer sinks run in their own process: start-up failures are still one synchronous line, the
SimWorld's new model reaches the child after a reset, joint states reach it through shared memory
in their place among the other events, a killed child neither stops nor slows the run (one
warning), the child goes away when its parent dies (no server left on the port), and the page it
serves renders in headless Chromium with its buttons reaching the parent's RunControl."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import test_viewer_browser as pages

os.environ.setdefault("MUJOCO_GL", "egl")

from rerun.chunk import RrdReader

from twin.config import load_cell_config
from twin.errors import TwinError
from twin.events import (
    RECORDED_STATE_HZ,
    DecisionEvent,
    EventBus,
    JointStateColumns,
    JointStateEvent,
    OutcomeEvent,
)
from twin.runtime import RunControl
from twin.sim.world import SimWorld
from twin.types import Outcome, Primitive
from viewer import sinks as sinks_module
from viewer.sink import SinkRequest, free_port
from viewer.sinks import start_sinks

REPO = Path(__file__).resolve().parents[1]
browser = pages.browser  # the headless Chromium fixture of the viewer's browser tests


def _request(**overrides) -> SinkRequest:
    return SinkRequest(**{"port": free_port(), **overrides})


def _child_cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"  # a zombie has exited already


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def _wait(condition, timeout: float, message: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, message
        time.sleep(0.05)


def test_a_port_taken_after_the_probe_is_still_a_one_line_error_from_the_child(busy_port, monkeypatch):
    """The parent's early port probe is skipped: the child's own bind fails and says so, in time."""
    monkeypatch.setattr(sinks_module, "_probe_live_viewer", lambda request: (request, []))
    with pytest.raises(TwinError) as error:
        start_sinks(_request(viewer="viser", port=busy_port), EventBus(), RunControl(), None)
    message = str(error.value)
    assert message.startswith(f"viser viewer cannot listen on 127.0.0.1:{busy_port}") and "\n" not in message


def test_a_recording_that_cannot_be_written_fails_at_start(tmp_path):
    with pytest.raises(TwinError, match=r"--record .*run\.rrd: folder .*nope does not exist"):
        start_sinks(_request(record=str(tmp_path / "nope" / "run.rrd")), EventBus(), None, None)


def _index(path: Path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream()}


def _recording_a_scene(tmp_path: Path):
    """A static-easy scene (seed 1) and a sinks' process recording it to tmp_path / run.rrd."""
    config = load_cell_config()
    world = SimWorld(config, seed=1)
    world.reset("static-easy", seed=1)
    record = tmp_path / "run.rrd"
    bus = EventBus()
    (host,) = start_sinks(_request(record=str(record)), bus, RunControl(), world)
    return config, world, record, bus, host


def test_the_child_redraws_the_new_scene_after_a_reset(tmp_path):
    """static-easy has 4 objects, static-hard 10: obj_09 can only come from the re-sent model."""
    config, world, record, bus, host = _recording_a_scene(tmp_path)
    assert host.pid != os.getpid() and "viewer.sink_child" in _child_cmdline(host.pid)
    park = np.radians(config.robot.park_deg)
    bus.publish(JointStateEvent(time=0.0, measured=park, object_poses=world.object_poses()))
    assert host.wait_idle()
    world.reset("static-hard", seed=1)
    bus.publish(JointStateEvent(time=1.0, measured=park, object_poses=world.object_poses()))
    host.close()
    assert not _alive(host.pid)
    entities = _index(record)
    assert "/world/twin/objects/obj_00/mesh" in entities
    assert "/world/twin/objects/obj_09/mesh" in entities, "the second scene's objects were not drawn"
    assert "/world/twin/robot/link_1/mesh" in entities


def test_a_killed_child_warns_once_and_publishing_stays_fast(capsys):
    bus = EventBus()
    port = free_port()
    (host,) = start_sinks(_request(viewer="viser", port=port), bus, RunControl(), None)
    try:
        assert _listening(port)
        os.kill(host.pid, signal.SIGKILL)
        _wait(lambda: not host.alive, 10, "the parent did not notice its viewer process died")
        started = time.perf_counter()
        for i in range(2000):
            bus.publish(JointStateEvent(time=i / 100, measured=np.zeros(6)))
        publish_s = time.perf_counter() - started
        assert publish_s < 0.5, f"publishing 2000 events took {publish_s:.2f} s after the child died"
        time.sleep(0.5)
    finally:
        host.close()
    err = capsys.readouterr().err
    assert err.count("warning: viewer process ended unexpectedly (exit code -9)") == 1, err
    assert not _listening(port)


def test_a_stalled_child_neither_blocks_publishing_nor_hangs_close():
    """The child stops reading (SIGSTOP): the ring fills, the forwarder waits, the bus drops the
    oldest events, publishing stays fast, and close() still returns (the child is killed)."""
    bus = EventBus()
    (host,) = start_sinks(_request(record=None, viewer="viser"), bus, RunControl(), None)
    os.kill(host.pid, signal.SIGSTOP)
    try:
        maps = [np.full((16, 224, 224), i, np.float32) for i in range(12)]  # 12 x 3.2 MB
        primitive = Primitive("grasp", (0.0, 0.4, -0.36), 0.0)
        publish_s = 0.0
        for step in range(800):  # ~5 GB through a 64 MB ring, more events than the queue and a batch hold
            started = time.perf_counter()
            q_maps = {"grasp": maps[step % 12], "push": maps[(step + 1) % 12]}
            bus.publish(DecisionEvent(step, 0, primitive, 0.5, q_maps=q_maps))
            publish_s += time.perf_counter() - started
            time.sleep(0.001)
        assert publish_s < 0.5, f"publishing took {publish_s:.2f} s while the viewer was stalled"
        assert host.dropped > 0  # the forwarder fell behind and the bus dropped old events
        closing = time.perf_counter()
        host.close(timeout=2.0)
        assert time.perf_counter() - closing < 15.0
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(host.pid, signal.SIGKILL)
    assert not _alive(host.pid)


def test_the_child_exits_when_its_parent_is_killed(tmp_path):
    port = free_port()
    script = textwrap.dedent(f"""
        import time
        from twin.events import EventBus
        from viewer.sink import SinkRequest
        from viewer.sinks import start_sinks
        (host,) = start_sinks(SinkRequest(viewer="viser", port={port}), EventBus(), None, None)
        print("child", host.pid, flush=True)
        time.sleep(120)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        line = parent.stdout.readline()
        assert line.startswith("viewer: http://127.0.0.1:"), line
        line = parent.stdout.readline()
        assert line.startswith("child "), line
        child = int(line.split()[1])
        assert _alive(child) and _listening(port)
        parent.kill()
        parent.wait(timeout=10)
        _wait(lambda: not _alive(child), 15, "the viewer process outlived its parent")
        assert not _listening(port), "a server still holds the viewer's port"
    finally:
        parent.kill()
        parent.wait(timeout=10)


def test_twin_run_goes_on_when_its_viewer_process_is_killed():
    command = [sys.executable, "-m", "twin.cli", "run", "--scenario", "static-easy", "--episodes", "2",
               "--policy", "heuristic",
               "--viewer", "viser", "--viewer-port", str(free_port())]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                               env=dict(os.environ, MUJOCO_GL="egl"))
    lines: list[str] = []
    killed_at = None
    try:
        for line in process.stdout:
            lines.append(line)
            if killed_at is None and line.startswith("episode ") and " action " in line:
                children = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
                viewer = [int(pid) for pid in children if "viewer.sink_child" in _child_cmdline(int(pid))]
                assert len(viewer) == 1, children
                os.kill(viewer[0], signal.SIGKILL)
                killed_at = len(lines)
        assert process.wait(timeout=120) == 0, "".join(lines)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    output = "".join(lines)
    assert killed_at is not None, output
    after = [line for line in lines[killed_at:] if line.startswith("episode ") and " action " in line]
    assert len(after) >= 2, f"the run did not go on after the viewer died:\n{output}"
    assert output.count("viewer process ended unexpectedly") == 1, output
    assert "completion" in output  # the run's summary


def test_joint_states_skip_the_forwarder_and_keep_their_place_among_the_steps(tmp_path):
    """Joint states at 100 Hz for 0.6 s with a browser on the page: the forwarder sends none of them
    (each send wakes a thread of the run's process, and the loop pays), the child still gets every
    one through shared memory, and the recording puts each on the step of the step-level event
    published before it."""
    from tools.stand_in_browser import StandInBrowser

    config = load_cell_config()
    world = SimWorld(config, seed=1)
    world.reset("static-easy", seed=1)
    record = tmp_path / "run.rrd"
    request = _request(viewer="viser", record=str(record))
    bus = EventBus()
    (host,) = start_sinks(request, bus, RunControl(), world)
    park = np.radians(config.robot.park_deg)
    primitive = Primitive("grasp", (0.0, 0.4, -0.36), 0.0)
    sent: list[str] = []
    try:
        client = StandInBrowser(request.port)
        _wait(lambda: host.watched, 10, "the parent never heard that a browser connected")
        original = host.send
        host.send = lambda message, wait_s=-1: (sent.append(message[0]), original(message, wait_s))
        for i in range(60):
            if i == 30:
                bus.publish(OutcomeEvent(step=7, episode=0, outcome=Outcome(primitive, True, 1.0)))
            bus.publish(JointStateEvent(time=2 * i / RECORDED_STATE_HZ, measured=park + 0.001 * i,
                                        commanded=park, object_poses=world.object_poses()))
            time.sleep(0.01)
        assert host.wait_idle()
        host.send = original
        client.close()
    finally:
        host.close()
    assert sent.count("events") == 1, sent  # the outcome's
    assert _recorded_joint_steps(record) == [0] * 30 + [7] * 30


def _recorded_joint_steps(record: Path) -> list[int]:
    """The step of each recorded arm state, in simulated-time order."""
    rows = []
    for chunk in RrdReader(record).stream():
        if chunk.entity_path == "/joints/measured_deg":
            batch = chunk.to_record_batch()
            times = batch.column("sim_time").cast("int64").to_pylist()  # nanoseconds
            rows.extend(zip(times, batch.column("step").to_pylist(), strict=True))
    return [step for _, step in sorted(rows)]


def test_batched_joint_states_take_the_ring_in_one_write_and_keep_their_place(tmp_path):
    """A run that only records publishes its arm's states in batches (JointStateColumns, one per
    motion): each goes into the shared ring whole, the forwarder sends none of them, and every state
    of a batch lands on the step of the event published before the batch."""
    config, world, record, bus, host = _recording_a_scene(tmp_path)
    park = np.radians(config.robot.park_deg)
    primitive = Primitive("grasp", (0.0, 0.4, -0.36), 0.0)
    sent: list[str] = []
    try:
        original = host.send
        host.send = lambda message, wait_s=-1: (sent.append(message[0]), original(message, wait_s))
        for batch in range(6):
            if batch == 3:
                bus.publish(OutcomeEvent(step=7, episode=0, outcome=Outcome(primitive, True, 1.0)))
            states = [JointStateEvent(time=2 * i / RECORDED_STATE_HZ, measured=park + 0.001 * i,
                                      commanded=park, gripper_width=0.03, object_poses=world.object_poses())
                      for i in range(10 * batch, 10 * batch + 10)]
            bus.publish(JointStateColumns.pack(states))
        assert host.wait_idle()
        host.send = original
    finally:
        host.close()
    assert sent.count("events") == 1, sent  # the outcome's
    assert _recorded_joint_steps(record) == [0] * 30 + [7] * 30


@pytest.mark.browser
def test_the_page_served_by_the_child_follows_the_arm_and_its_buttons_reach_the_run(browser):
    config = load_cell_config()
    world = SimWorld(config, seed=1)
    world.reset("static-easy", seed=1)
    bus, control = EventBus(), RunControl()
    (host,) = start_sinks(_request(viewer="viser", control=True), bus, control, world)
    url = next(line.split()[1] for line in host.lines if line.startswith("viewer: "))
    try:
        assert host.pid != os.getpid()
        page = pages._open(browser, url, "child_first_load")
        parked = pages._settled_shot(page, "child_parked")
        assert pages._filled_fraction(parked) > 0.10, "the canvas looks blank"
        moved_q = np.radians(config.robot.park_deg) + np.radians([-90.0, 30.0, 20.0, 0.0, 0.0, 0.0])
        bus.publish(JointStateEvent(time=1.0, measured=moved_q, gripper_width=0.033,
                                    object_poses=world.object_poses()))
        assert host.wait_idle()
        moved = pages._settled_shot(page, "child_moved")
        assert pages._changed(parked, moved).mean() > 0.02, "the drawn arm did not move"

        control.pause()  # the parent's state reaches the page ...
        shows_paused = "() => [...document.querySelectorAll('input')].some(i => i.value === 'paused')"
        page.wait_for_function(shows_paused, timeout=30_000)
        page.get_by_role("button", name="Resume").click()  # ... and the page's buttons reach the parent
        _wait(lambda: not control.is_paused, 10, "Resume in the page did not resume the run")
        page.get_by_role("button", name="Stop").click()
        _wait(lambda: control.stop_requested, 10, "Stop in the page did not stop the run")
        page.close()
    finally:
        host.close()
