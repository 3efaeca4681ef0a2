"""SimArm moves the arm only through physics: it tracks trajectories with a real lag, never jumps,
reports state at >= 30 Hz, stops on request, and the jaws close with a force limit."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from twin.config import load_cell_config  # noqa: E402
from twin.sim.arm import SimArm  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402


@pytest.fixture()
def world():
    return SimWorld(load_cell_config())


def _swing(start: np.ndarray, delta: np.ndarray, duration: float, count: int = 50):
    tau = np.linspace(0.0, 1.0, count)
    s = tau * tau * (3 - 2 * tau)
    return tau * duration, start + s[:, None] * delta


def test_follows_a_trajectory_through_physics_without_jumps(world):
    states = []
    arm = SimArm(world, on_state=states.append)
    start = arm.joint_positions()
    delta = np.radians([-60.0, 20.0, -15.0, 30.0, 20.0, 90.0])
    times, q = _swing(start, delta, 1.5)
    t0 = world.data.time
    arm.follow_trajectory(times, q)
    assert np.max(np.abs(arm.joint_positions() - q[-1])) < 2e-3
    assert world.data.time - t0 >= 1.5  # physics time passed: no shortcut
    measured = np.array([s.measured for s in states])
    commanded = np.array([s.commanded for s in states])
    stamps = np.array([s.time for s in states])
    assert np.all(np.diff(stamps) <= 1 / 30 + 1e-9)  # >= 30 Hz of simulated time
    # the arm lags its targets while moving (actuator dynamics), but by little
    lag = np.max(np.abs(commanded - measured), axis=1)
    assert lag.max() > 1e-3
    assert lag.max() < 0.1
    # no teleport: between two reports no joint moved faster than 720 deg/s
    speeds = np.abs(np.diff(measured, axis=0)) / np.diff(stamps)[:, None]
    assert speeds.max() < np.radians(720)
    assert states[-1].gripper_width == pytest.approx(0.033, abs=5e-4)


def test_batched_states_are_the_states_sent_one_by_one():
    """A recording gets the states in batches (JointStateColumns, copied by one MuJoCo call per
    state); they must be what single events say: same stamps, joints, ghost, jaw gap and object
    poses (the batch reads them after the physics step, the single event before: 1 ms apart)."""
    from twin.scenarios import get_scenario

    streams = {}
    for batch in (1, 64):
        world = SimWorld(load_cell_config(), seed=3)
        world.reset(get_scenario("static-easy"), 3)
        received = []
        arm = SimArm(world, on_state=received.append, state_rate_hz=25.0, state_batch=batch)
        start = arm.joint_positions()
        arm.follow_trajectory(*_swing(start, np.radians([-30.0, 10.0, -10.0, 20.0, 10.0, 45.0]), 1.0))
        arm.gripper_close(0.5)
        streams[batch] = [s for event in received for s in (event.unpack() if batch > 1 else [event])]
    single, batched = streams[1], streams[64]
    assert len(batched) == len(single) > 30
    assert [s.time for s in batched] == [s.time for s in single]
    for one, many in zip(single, batched, strict=True):
        np.testing.assert_array_equal(many.measured, one.measured)
        np.testing.assert_array_equal(many.commanded, one.commanded)
        assert many.gripper_width == pytest.approx(one.gripper_width, abs=1e-4)
        assert list(many.object_poses) == list(one.object_poses) != []
        for name, pose in one.object_poses.items():
            np.testing.assert_allclose(many.object_poses[name], pose, atol=1e-3)
    widths = [s.gripper_width for s in batched]
    assert max(widths) - min(widths) > 0.02  # the jaws did close while states were taken


def test_trajectory_starting_later_ramps_from_the_current_command(world):
    arm = SimArm(world)
    start = arm.joint_positions()
    target = start + np.radians([10.0, 0, 0, 0, 0, 0])
    arm.follow_trajectory(np.array([0.8]), target[None, :])
    assert np.max(np.abs(arm.joint_positions() - target)) < 2e-3


def test_stop_from_another_thread_holds_the_arm_where_it_is(world):
    moving = threading.Event()
    t0 = world.data.time
    arm = SimArm(world, on_state=lambda state: moving.set() if state.time > t0 + 1.0 else None)
    start = arm.joint_positions()
    times, q = _swing(start, np.radians([-120.0, 0, 0, 0, 0, 0]), 30.0, count=200)
    mover = threading.Thread(target=arm.follow_trajectory, args=(times, q))
    mover.start()
    assert moving.wait(timeout=30)  # one simulated second into the 30 s move
    arm.stop()
    mover.join(timeout=10)
    assert not mover.is_alive()
    assert world.data.time - t0 < 29.0  # stopped well before the end
    np.testing.assert_allclose(arm.commanded_positions(), arm.joint_positions(), atol=1e-9)
    assert np.max(np.abs(arm.joint_positions() - q[-1])) > 0.1


def test_gripper_closes_fully_on_nothing_and_opens_fully(world):
    arm = SimArm(world)
    assert arm.gripper_close(1.0) == pytest.approx(0.001, abs=3e-4)
    arm.gripper_open()
    assert arm.gripper_width() == pytest.approx(0.033, abs=3e-4)


def test_gripper_force_level_scales_the_actuator_limit():
    """Squeezing a fixed post: the actuator force settles at the force limit times the level."""
    import mujoco

    from twin.kinematics import Kinematics

    config = load_cell_config()
    tcp = Kinematics(config.robot.tcp_offset).fk(np.radians(config.robot.park_deg), frame="tcp")[:3, 3]

    def add_post(spec: mujoco.MjSpec) -> None:  # a static 20 mm cube between the parked jaws
        post = spec.worldbody.add_body(name="post", pos=list(tcp))
        post.add_geom(name="post", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.01])

    world = SimWorld(config, extra_spec=add_post)
    arm = SimArm(world)
    gripper = world.model.actuator("gripper").id
    limit = float(world.model.actuator_forcerange[gripper, 1])
    for level in (0.4, 1.0):
        arm.gripper_open()
        gap = arm.gripper_close(level)
        assert gap == pytest.approx(0.020, abs=2.5e-3)  # stopped on the post (soft contact)
        assert abs(float(world.data.actuator_force[gripper])) == pytest.approx(level * limit, rel=0.05)


def test_bad_force_level_is_refused(world):
    from twin.errors import TwinError

    with pytest.raises(TwinError, match="force level 1.5"):
        SimArm(world).gripper_close(1.5)
