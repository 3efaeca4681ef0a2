"""The viewer sinks stay out of the loop's way, fail clearly on a busy port, and draw the right
things: geometry from the twin's model, body poses that agree with the kinematics, Q-map colours."""

from __future__ import annotations

import os
import threading
import time

import mujoco
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from tools.stand_in_browser import StandInBrowser

from twin.config import load_cell_config
from twin.errors import TwinError
from twin.events import (
    DecisionEvent,
    EventBus,
    JointStateColumns,
    JointStateEvent,
    ObservationEvent,
    OutcomeEvent,
)
from twin.kinematics import Kinematics
from twin.types import CameraIntrinsics, Heightmaps, Outcome, Primitive, RGBDFrame
from viewer.mjgeometry import geom_mesh, visible_geom_meshes
from viewer.model_scene import BodyNodes, ModelPose, drawable_model, position_wxyz_to_pose
from viewer.primitive_pose import GripperPlacer
from viewer.qmaps import QMapChoice, heat_rgba, masks_rgba, select_scores
from viewer.run_state import RunState
from viewer.scores import NO_SCORE, TOP_LEVEL, QuantisedScores
from viewer.sink import Sink, SinkRequest, ensure_port_free
from viewer.sinks import start_sinks


def _request(**overrides) -> SinkRequest:
    return SinkRequest(**{"port": 0, **overrides})


class SlowSink(Sink):
    queue_size = 8

    def __init__(self, bus: EventBus, fail_first: bool = False) -> None:
        super().__init__(bus, name="slow-sink")
        self.handled: list[float] = []
        self.fail_first = fail_first

    def handle(self, event) -> None:
        if self.fail_first and not self.handled:
            self.handled.append(-1.0)
            raise RuntimeError("a viewer bug")
        time.sleep(0.02)
        self.handled.append(event.time)


def test_a_slow_sink_never_slows_the_publisher_and_keeps_the_newest_events():
    bus = EventBus()
    sink = SlowSink(bus)
    sink.start()
    started, started_cpu = time.perf_counter(), time.thread_time()
    for i in range(2000):
        bus.publish(JointStateEvent(time=float(i), measured=np.zeros(6)))
    publish_s, publish_cpu_s = time.perf_counter() - started, time.thread_time() - started_cpu
    assert sink.wait_idle(timeout=5.0)
    sink.close()
    # waiting for the sink would take 2000 x 20 ms = 40 s; the publisher's own CPU time does not
    # grow when other processes share the cores, its wall time does
    assert publish_s < 4.0, f"publishing 2000 events took {publish_s:.3f} s: it waited for the sink"
    assert publish_cpu_s < 0.2, f"publishing 2000 events cost {publish_cpu_s:.3f} s of CPU"
    assert sink.dropped > 1000  # the sink lost the old events ...
    assert sink.handled[-1] == 1999.0  # ... and saw the newest one
    assert len(sink.handled) < 100


def test_a_failing_handler_warns_and_the_sink_keeps_going(caplog):
    bus = EventBus()
    sink = SlowSink(bus, fail_first=True)
    sink.start()
    for i in range(3):
        bus.publish(JointStateEvent(time=float(i), measured=np.zeros(6)))
        time.sleep(0.05)
    assert sink.wait_idle()
    sink.close()
    assert sink.handled[1:] == [1.0, 2.0]
    assert "a viewer bug" in caplog.text


def test_no_viewer_and_no_recording_start_nothing():
    assert start_sinks(_request(), EventBus(), control=None, world=None) == []


def test_a_busy_port_is_a_one_line_error_naming_it(busy_port):
    with pytest.raises(TwinError) as error:
        start_sinks(_request(viewer="viser", port=busy_port), EventBus(), control=None, world=None)
    message = str(error.value)
    assert f"127.0.0.1:{busy_port}" in message and "\n" not in message
    with pytest.raises(TwinError, match=f"rerun web viewer cannot listen on 127.0.0.1:{busy_port}"):
        start_sinks(_request(viewer="rerun", port=busy_port), EventBus(), control=None, world=None)


def test_a_busy_port_with_viewer_optional_warns_and_runs_on(busy_port, capsys):
    bus = EventBus()
    sinks = start_sinks(_request(viewer="viser", port=busy_port, optional=True), bus, None, None)
    assert sinks == []
    assert "warning: viewer not started" in capsys.readouterr().out
    bus.publish(JointStateEvent(time=0.0, measured=np.zeros(6)))  # the loop goes on


def test_an_optional_live_rerun_viewer_on_a_busy_port_still_records(busy_port, tmp_path, capsys):
    bus = EventBus()
    record = tmp_path / "run.rrd"
    request = _request(viewer="rerun", port=busy_port, optional=True, record=str(record))
    sinks = start_sinks(request, bus, None, None)
    out = capsys.readouterr().out
    assert len(sinks) == 1 and "warning: viewer not started" in out
    assert f"recording: {record}" in out and "viewer: http" not in out  # recording, no live viewer
    for sink in sinks:
        sink.close()
    assert record.is_file()


def test_port_probe_rejects_out_of_range_ports():
    with pytest.raises(TwinError, match="port 70000: expected 1..65535"):
        ensure_port_free("127.0.0.1", 70000, "viser viewer")


def test_run_state_rolling_grasp_success_and_actions_per_second():
    state = RunState()
    grasp = Primitive("grasp", (0.0, 0.4, -0.37), 0.0)
    push = Primitive("push", (0.0, 0.4, -0.37), 0.0)
    results = [(grasp, True), (grasp, False), (push, True), (grasp, True)]
    for i, (primitive, success) in enumerate(results):
        outcome = Outcome(primitive, success=success, reward=1.0 if success else 0.0)
        state.update(OutcomeEvent(step=i, episode=0, outcome=outcome), now=10.0 + 0.5 * i)
    assert state.rolling_grasp_success == pytest.approx(2 / 3)  # pushes do not count
    assert state.actions_per_second == pytest.approx(2.0)
    assert state.panel_lines()["grasp success"] == "67 %"
    state.update(OutcomeEvent(step=4, episode=0, outcome=Outcome(grasp, True, 1.0),
                              rolling_grasp_success=0.25))
    assert state.panel_lines()["grasp success"] == "25 %"  # the loop's own figure wins when sent


def test_qmap_selection_colours_and_masks():
    maps = np.zeros((16, 4, 4), np.float32)
    maps[3, 1, 2] = 5.0
    maps[:, 0, 0] = -np.inf  # masked out everywhere
    maps[5, 3, 3] = np.nan  # ... and in one rotation only
    best = select_scores({"grasp": maps}, QMapChoice("chosen"), "grasp")
    assert best[1, 2] == pytest.approx(5.0) and np.isnan(best[0, 0]) and best[3, 3] == 0.0
    rotation = select_scores({"grasp": maps}, QMapChoice("grasp", 5), "grasp")
    assert rotation[1, 2] == 0.0 and np.isnan(rotation[3, 3])
    assert select_scores({"grasp": maps}, QMapChoice("grasp", 16), "grasp") is None
    assert select_scores({"grasp": maps}, QMapChoice("push"), "grasp") is None
    rgba = heat_rgba(best, alpha=0.5, fade=0.8)
    assert rgba[0, 0, 3] == 0  # invalid pixels are transparent
    assert rgba[1, 2, 3] == 128 and abs(int(rgba[1, 1, 3]) - 255 * 0.5 * 0.2) <= 1  # low scores fade
    assert not np.array_equal(rgba[1, 2, :3], rgba[1, 1, :3])
    mask = np.zeros((32, 32), bool)
    mask[10, 10] = True
    overlay = masks_rgba({"grasp": mask})
    assert overlay[10, 13, 3] > 0 and overlay[10, 15, 3] == 0  # a sparse mask is drawn as a 3 px dot


@pytest.fixture(scope="module")
def robot_model():
    model, _ = drawable_model(None, load_cell_config())
    return model


def test_geometry_comes_from_the_visual_geoms_only(robot_model):
    meshes = visible_geom_meshes(robot_model)
    visual = [g for g in range(robot_model.ngeom) if robot_model.geom_group[g] == 2]
    assert len(meshes) == len(visual) > 5
    box = next(g for g in visual if robot_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX)
    extents = np.ptp(geom_mesh(robot_model, box).vertices, axis=0)
    np.testing.assert_allclose(extents, 2 * robot_model.geom_size[box], atol=1e-6)
    capsule = next(g for g in visual if robot_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE)
    radius, half = robot_model.geom_size[capsule][:2]
    np.testing.assert_allclose(np.ptp(geom_mesh(robot_model, capsule).vertices[:, 2]), 2 * (half + radius),
                               atol=1e-6)


def test_drawn_link_poses_agree_with_the_kinematics(robot_model):
    config = load_cell_config()
    kinematics = Kinematics(config.robot.tcp_offset)
    pose = ModelPose(robot_model)
    rng = np.random.default_rng(3)
    flange = mujoco.mj_name2id(robot_model, mujoco.mjtObj.mjOBJ_SITE, "robot/flange")
    for _ in range(20):
        q = rng.uniform(kinematics.lower, kinematics.upper)
        pose.set_state(q, gripper_width=0.02)
        np.testing.assert_allclose(pose.site_pose(flange), kinematics.fk(q, "flange"), atol=1e-6)
    jaw = pose.jaw_qpos
    np.testing.assert_allclose(pose.data.qpos[jaw], [0.0095, 0.0095])  # 20 mm gap -> 9.5 mm per jaw


def test_a_run_of_states_poses_the_bodies_as_setting_each_state_in_turn_does():
    """The recorder poses a whole run of joint states at once (ModelPose.poses_through): every
    body must be where setting the states one by one puts it: arm, jaws, objects carried or not."""
    from twin.scenarios import get_scenario
    from twin.sim.world import SimWorld

    config = load_cell_config()
    world = SimWorld(config, seed=4)
    world.reset(get_scenario("static-easy"), 4)
    model, qpos = drawable_model(world, config)
    kinematics = Kinematics(config.robot.tcp_offset)
    rng = np.random.default_rng(4)
    resting = world.object_poses()
    carried = next(iter(resting))
    states = []
    for i in range(12):
        poses = dict(resting)
        turn = np.eye(4)
        turn[:3, :3] = position_wxyz_to_pose(np.zeros(3), rng.normal(size=4) / 2 + [1, 0, 0, 0])[:3, :3]
        turn[:3, 3] = rng.uniform(-0.05, 0.05, 3)
        poses[carried] = resting[carried] @ turn if i % 3 else resting[carried]  # held still now and then
        states.append(JointStateEvent(time=i / 25, measured=rng.uniform(kinematics.lower, kinematics.upper),
                                      gripper_width=float(rng.choice([0.002, 0.02, 0.033, 0.034])),
                                      object_poses=poses))
    one_by_one = ModelPose(model, qpos)
    bodies = np.arange(model.nbody)
    expected = []
    for state in states:
        one_by_one.set_state(state.measured, state.gripper_width, state.object_poses)
        expected.append(np.concatenate([one_by_one.data.xpos, one_by_one.data.xquat], axis=1))
    got = ModelPose(model, qpos).poses_through(JointStateColumns.pack(states), bodies)
    np.testing.assert_allclose(got, np.stack(expected), atol=1e-12)
    carried_body = ModelPose(model, qpos).object_body(carried)
    assert np.ptp(got[:, carried_body, :3], axis=0).max() > 0.01  # the carried object did move


def test_body_frames_nest_as_the_bodies_do_and_one_joint_resends_one_orientation(robot_model):
    import viser

    from viewer.sink import free_port

    server = viser.ViserServer(port=free_port(), verbose=False)
    try:
        pose = ModelPose(robot_model)
        nodes = BodyNodes(server.scene, "/robot", robot_model)
        rng = np.random.default_rng(5)
        kinematics = Kinematics(load_cell_config().robot.tcp_offset)
        q = rng.uniform(kinematics.lower, kinematics.upper)
        pose.set_state(q, gripper_width=0.02)
        nodes.update(pose.data.xpos, pose.data.xquat)
        for body, frame in nodes.frames.items():  # compose the frames down the tree: world poses
            world = position_wxyz_to_pose(frame.position, frame.wxyz)
            anchor = nodes.anchors[body]
            while anchor >= 0:
                parent = nodes.frames[anchor]
                world = position_wxyz_to_pose(parent.position, parent.wxyz) @ world
                anchor = nodes.anchors[anchor]
            np.testing.assert_allclose(world, pose.body_pose(body), atol=1e-9)
        sent = nodes.messages
        q[5] += 0.3  # the wrist: only link 6 turns relative to link 5; the gripper rides along
        pose.set_state(q, gripper_width=0.02)
        assert nodes.update(pose.data.xpos, pose.data.xquat) == 1 and nodes.messages == sent + 1
        pose.set_state(q, gripper_width=0.03)  # the jaws slide: two positions
        assert nodes.update(pose.data.xpos, pose.data.xquat) == 2 and nodes.messages == sent + 3
        assert nodes.update(pose.data.xpos, pose.data.xquat) == 0 and nodes.messages == sent + 3
    finally:
        server.stop()


def test_gripper_ghost_closes_its_jaws_along_the_primitive_angle(robot_model):
    pose = ModelPose(robot_model)
    placer = GripperPlacer(pose)
    left = mujoco.mj_name2id(robot_model, mujoco.mjtObj.mjOBJ_BODY, "robot/jaw_left_link")
    right = mujoco.mj_name2id(robot_model, mujoco.mjtObj.mjOBJ_BODY, "robot/jaw_right_link")
    for phi in (0.0, 0.7, 2.0):
        xpos, _ = placer.place(Primitive("grasp", (0.05, 0.40, -0.36), phi))
        across = xpos[left] - xpos[right]
        assert abs(across[2]) < 1e-6  # jaws side by side, level
        direction = across[:2] / np.linalg.norm(across[:2])
        assert abs(abs(direction @ [np.cos(phi), np.sin(phi)]) - 1.0) < 1e-6
        body = mujoco.mj_name2id(robot_model, mujoco.mjtObj.mjOBJ_BODY, "robot/xeg32")
        assert xpos[body][2] > -0.36 + 0.05  # the gripper body is above the tcp: pointing down


def _viser_sink(bus: EventBus):
    from viewer.sink import free_port
    from viewer.viser_viewer import ViserSink

    return ViserSink(bus, None, None, load_cell_config(), port=free_port(), announce=False)


def test_the_viser_viewer_draws_a_fast_joint_stream_at_30_hz_or_more():
    from viewer.viser_viewer import wait_for_clients

    bus = EventBus()
    sink = _viser_sink(bus)
    assert sink.viewer._grid.visible  # real mode's robot-only model gets a grid for a table
    browser = StandInBrowser(sink.server.get_port())
    assert wait_for_clients(sink.server, 1)
    sink.start()
    try:
        started = time.monotonic()
        i = 0
        while time.monotonic() - started < 2.0:  # a 200 Hz stream, as the sim publishes when fast
            q = np.radians([90.0 - i % 90, 0.0, 0.0, 0.0, -90.0, 0.0])
            bus.publish(JointStateEvent(time=i / 200, measured=q, gripper_width=0.02))
            i += 1
            time.sleep(0.005)
        elapsed = time.monotonic() - started
        assert sink.wait_idle()
    finally:
        sink.close()
        browser.close()
    rate = sink.viewer.joint_updates / elapsed
    assert rate >= 30.0, f"the arm was redrawn at {rate:.1f} Hz"
    assert sink.viewer.joint_updates < i / 2  # coalesced: not every event is sent to the browsers


def _observation_and_decision(config) -> tuple[ObservationEvent, DecisionEvent]:
    ws, camera = config.workspace, config.camera
    intrinsics = CameraIntrinsics(64, 48, camera.fx / 10, camera.fy / 10, 32.0, 24.0)
    depth = np.full((48, 64), 0.5, np.float32)
    frame = RGBDFrame(np.full((48, 64, 3), 200, np.uint8), depth, intrinsics, 0.0)
    size = ws.heightmap_size
    heightmaps = Heightmaps(np.zeros((size, size, 3), np.uint8), np.zeros((size, size), np.float32), ws)
    observation = ObservationEvent(step=1, episode=0, frame=frame, heightmaps=heightmaps,
                                   camera_pose=camera.pose)
    q_maps = np.zeros((16, size, size), np.float32)
    q_maps[2, 100, 100] = 1.0
    mask = np.zeros((size, size), bool)
    mask[100, 100] = True
    primitive = Primitive("grasp", (0.0, 0.42, ws.table_z + 0.01), 0.4, pixel=(100, 100), rotation=2)
    decision = DecisionEvent(step=1, episode=0, primitive=primitive, q_value=1.0, q_maps={"grasp": q_maps},
                             masks={"grasp": mask})
    return observation, decision


def test_the_viser_viewer_draws_nothing_for_nobody_and_catches_up_when_a_browser_connects():
    from viewer.viser_viewer import JOINT_RATE_HZ, POINT_STRIDE, wait_for_clients

    bus = EventBus()
    sink = _viser_sink(bus)
    viewer = sink.viewer
    observation, decision = _observation_and_decision(viewer.config)
    sink.start()
    browser = None
    try:
        moved = np.radians([30.0, 10.0, 0.0, 0.0, -90.0, 0.0])
        bus.publish(JointStateEvent(time=0.1, measured=moved, gripper_width=0.02))
        bus.publish(observation)
        bus.publish(decision)
        assert sink.wait_idle()
        time.sleep(3 / JOINT_RATE_HZ)  # several ticks with nobody watching
        assert viewer.joint_updates == 0 and not viewer._qmap.visible and not viewer._points.visible
        assert not viewer.tool_nodes.visible

        browser = StandInBrowser(sink.server.get_port())
        assert wait_for_clients(sink.server, 1)
        deadline = time.monotonic() + 5.0
        while viewer.joint_updates == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(2 / JOINT_RATE_HZ)
        assert viewer.joint_updates >= 1  # the arm as last published, drawn for the new browser
        joint = viewer.pose.arm_qpos[0]
        assert viewer.pose.data.qpos[joint] == pytest.approx(moved[0])
        assert viewer._qmap.visible and viewer._points.visible and viewer.tool_nodes.visible
        every = -(-64 // POINT_STRIDE) * -(-48 // POINT_STRIDE)  # every POINT_STRIDE-th pixel of 64 x 48
        assert viewer._points.points.shape == (every, 3)
        assert not viewer._masks.visible and not viewer._masks.image.any()  # off by default: not drawn
        viewer._show_masks.value = True  # as if the browser's checkbox was ticked
        deadline = time.monotonic() + 5.0
        while not viewer._masks.visible and time.monotonic() < deadline:
            time.sleep(0.01)
        assert viewer._masks.visible and viewer._masks.image[100, 100, 3] > 0  # the grasp pixel

        updates = viewer.joint_updates, viewer.scene_updates
        bus.publish(JointStateEvent(time=0.2, measured=moved, gripper_width=0.02))  # the arm holds still
        assert sink.wait_idle()
        time.sleep(3 / JOINT_RATE_HZ)
        assert viewer.joint_updates == updates[0] + 1 and viewer.scene_updates == updates[1]  # not re-sent
    finally:
        sink.close()
        if browser is not None:
            browser.close()


def test_sink_thread_ends_on_close():
    bus = EventBus()
    sink = SlowSink(bus)
    sink.start()
    sink.close()
    assert not any(t.name == "slow-sink" and t.is_alive() for t in threading.enumerate())
    assert not bus._subscriptions


def test_sparse_scores_are_widened_for_display_and_dense_ones_left_alone():
    from viewer.qmaps import spread_sparse

    sparse = np.zeros((40, 40), np.float32)
    sparse[20, 20] = 0.05  # a heuristic's one-pixel score
    spread = spread_sparse(sparse, radius=3)
    assert spread[20, 23] == pytest.approx(0.05) and spread[20, 24] == 0.0
    dense = np.random.default_rng(1).random((40, 40)).astype(np.float32)
    np.testing.assert_array_equal(spread_sparse(dense), dense)


def test_quantised_scores_keep_them_to_within_a_fifth_of_a_percent():
    rng = np.random.default_rng(0)
    finite = rng.normal(size=(16, 8, 8)).astype(np.float32)
    masked = finite.copy()
    masked[0, 0, 0] = np.nan
    masked[1, 2, 3] = -np.inf
    padded = rng.normal(size=(16, 12, 12)).astype(np.float32)[:, 2:10, 2:10]  # a view, as a net crops
    for maps in (finite, masked, padded):
        quantised = QuantisedScores.of(maps)
        valid = np.isfinite(maps)
        levels = quantised.levels
        assert levels.dtype == np.uint8 and levels.shape == maps.shape
        assert np.all(levels[~valid] == NO_SCORE) and np.all(levels[valid] >= 1)
        assert (quantised.low, quantised.high) == (maps[valid].min(), maps[valid].max())
        assert levels[valid].min() == 1 and levels[valid].max() == TOP_LEVEL  # the whole range used
        step = (quantised.high - quantised.low) / (TOP_LEVEL - 1)
        for rotation in (0, 1, 15):
            recovered = quantised.scores(rotation)
            here = valid[rotation]
            assert np.all(np.isnan(recovered[~here]))
            assert np.max(np.abs(recovered[here] - maps[rotation][here])) <= 0.5 * step + 1e-6
    flat = QuantisedScores.of(np.full((2, 3), 0.7, np.float32))  # one map, one value: nothing to spread
    assert flat.levels.shape == (1, 2, 3) and np.allclose(flat.scores(), 0.7)
    nothing = QuantisedScores.of(np.full((2, 3, 3), -np.inf, np.float32))
    assert np.all(nothing.levels == NO_SCORE) and np.all(np.isnan(nothing.scores()))


def test_a_new_scene_redraws_only_the_objects():
    """A reset recompiles the model with new objects; the arm's and the cell's fixed nodes stay."""
    from twin.scenarios import get_scenario
    from twin.sim.world import SimWorld
    from viewer.viser_viewer import wait_for_clients

    world = SimWorld(load_cell_config(), seed=1)
    world.reset(get_scenario("static-easy"), 1)
    sink = _viser_sink(EventBus())
    viewer = sink.viewer
    browser = StandInBrowser(sink.server.get_port())
    try:
        assert wait_for_clients(sink.server, 1)  # watched: a new model is drawn at once
        viewer.set_model(world.model)
        arm, cell, objects = viewer.robot_nodes, viewer.fixed_nodes, viewer.object_nodes
        first_objects = set(world.object_body_ids.values())
        world.reset(get_scenario("static-medium"), 2)
        viewer.set_model(world.model)
    finally:
        sink.close()
        browser.close()
    assert viewer.robot_nodes is arm and viewer.fixed_nodes is cell
    assert viewer.object_nodes is not objects
    assert set(objects.frames) == first_objects
    assert set(viewer.object_nodes.frames) == set(world.object_body_ids.values()) != first_objects
    assert cell.frames and not set(cell.frames) & set(viewer.object_nodes.frames)
    bin_body = world.model.body("bin").id
    np.testing.assert_allclose(cell.frames[bin_body].position, world.data.xpos[bin_body], atol=1e-9)


@pytest.mark.parametrize(("mode", "shown"), [("sim", False), ("real", True)])
def test_the_commanded_ghost_starts_shown_in_real_mode_only(mode, shown):
    """On the real arm the ghost shows where the controller was told to go; in the simulation only
    the servo lag, at ~18 % of the redraws' CPU, so it starts hidden there (the box still shows it)."""
    from viewer.sink import free_port
    from viewer.sinks import open_sinks

    request = _request(viewer="viser", port=free_port(), mode=mode)
    assert request.mode == mode
    sinks, _ = open_sinks(request, EventBus(), None, None)
    try:
        (viser_sink,) = sinks
        assert viser_sink.viewer._show_ghost.value is shown
    finally:
        for sink in sinks:
            sink.close()
