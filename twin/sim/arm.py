"""The simulated RA605 + XEG-32: a twin.interfaces.Robot that moves only through MuJoCo physics.

Nothing is teleported: a joint trajectory becomes position-actuator targets, interpolated linearly
in time between its waypoints and updated every physics step, and the arm follows them with the
actuators' gains and force limits. The jaws close with the gripper actuator's force limit (scaled by
the force level) and stop on whatever they hold, so the measured gap is the grasp sensor, as on the
real XEG-32. While anything moves, `on_state` receives a JointStateEvent at `state_rate_hz` of
simulated time and at most `max_state_wall_hz` of wall-clock time (measured and commanded joints,
jaw gap, object poses) so viewers can animate it; with `state_batch` > 1 it receives them as
JointStateColumns of up to that many instead, each motion command's before it returns (for a
recording, which needs them in order but not at once: in the loop a state cost ~0.1 ms as an event
of its own, ~0.01 ms as a row of a batch).

While the jaws hold something, MuJoCo's no-slip solver runs (HOLD_NOSLIP_ITERATIONS): with soft
contacts alone a held block crept between the pads and, at the start of the carry, shot out of them
at metres a second (most of the evaluation trials that ended "an object left the workspace"). It
runs only then because it doubles the cost of every physics step.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from twin.description import JAW_JOINTS, jaw_gap
from twin.errors import TwinError
from twin.events import JointStateColumns, JointStateEvent
from twin.poses import free_qpos_to_poses

HOLD_NOSLIP_ITERATIONS = 3
HELD_GAP_M = 1e-3  # jaws stopped at least this much short of closed: something is between them
WALL_RECHECK_STEPS = 4  # a state held back by the wall-clock limit: physics steps until the next look


class _ModelIndex:
    """The arm's addresses in the world's current model (SimWorld indexes them on every compile)
    plus what the gripper control needs: the jaws' velocity addresses, the force and stroke limits."""

    def __init__(self, world: Any) -> None:
        model = world.model
        self.arm_actuators = np.asarray(world.arm_actuator_ids)
        self.arm_qpos = np.asarray(world.arm_qpos_adr)
        self.arm_dof = np.asarray(world.arm_dof_adr)
        self.gripper_actuator = int(world.gripper_actuator_id)
        self.jaw_qpos = np.asarray(world.jaw_qpos_adr)
        self.jaw_dof = np.array([model.jnt_dofadr[model.joint(name).id] for name in JAW_JOINTS])
        self.gripper_forcerange = model.actuator_forcerange[self.gripper_actuator].copy()
        self.gripper_open_ctrl = float(model.actuator_ctrlrange[self.gripper_actuator, 1])
        self.gripper_closed_ctrl = float(model.actuator_ctrlrange[self.gripper_actuator, 0])
        self.object_names = tuple(world.object_body_ids)
        self.object_qpos = np.array([world.object_qpos_adr[name] for name in self.object_names], dtype=int)

    def gap(self, opening: float) -> float:
        """The jaw gap for a mean per-jaw opening (the jaws' joint limits are soft: physics may
        overshoot them by micrometres)."""
        return float(jaw_gap(min(max(opening, self.gripper_closed_ctrl), self.gripper_open_ctrl)))


class _StateBatch:
    """Rows for up to `size` states of one scene, each the sim's time, qpos and ctrl copied by one
    MuJoCo call between physics steps; the joints, jaw gap and object poses are taken out of them
    when the batch is sent (picking them out state by state, a dozen numpy calls, cost the loop
    ~3 % of a motion's time)."""

    SPEC = mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_CTRL

    def __init__(self, size: int, index: _ModelIndex, model: mujoco.MjModel) -> None:
        self.index = index
        self.count = 0
        self.rows = np.empty((size, mujoco.mj_stateSize(model, self.SPEC)))
        self._qpos = slice(1, 1 + model.nq)  # the layout: time, qpos, ctrl
        self._ctrl = slice(1 + model.nq, 1 + model.nq + model.nu)

    @property
    def full(self) -> bool:
        return self.count == len(self.rows)

    def add(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        mujoco.mj_getState(model, data, self.rows[self.count], self.SPEC)
        self.count += 1

    def take_columns(self) -> JointStateColumns:
        """The rows so far, as columns of their own; the batch starts empty again."""
        rows, ids = self.rows[: self.count], self.index
        self.count = 0
        qpos, ctrl = rows[:, self._qpos], rows[:, self._ctrl]
        free = qpos[:, ids.object_qpos[:, None] + np.arange(7)]  # (states, objects, 7)
        return JointStateColumns(times=rows[:, 0].copy(), measured=qpos[:, ids.arm_qpos],
                                 commanded=ctrl[:, ids.arm_actuators],
                                 gripper_widths=np.array([ids.gap(opening) for opening in
                                                          qpos[:, ids.jaw_qpos].mean(axis=1).tolist()]),
                                 object_names=ids.object_names, object_poses=free_qpos_to_poses(free))


def _sends_batched_states(command: Callable) -> Callable:
    """A motion command: the states batched while it ran are sent before it returns."""

    @functools.wraps(command)
    def run_and_send(self: SimArm, *args: Any, **kwargs: Any) -> Any:
        try:
            return command(self, *args, **kwargs)
        finally:
            self._send_batched_states()

    return run_and_send


class SimArm:
    """The Robot interface on a twin.sim.world.SimWorld."""

    def __init__(
        self,
        world: Any,
        on_state: Callable[[JointStateEvent | JointStateColumns], None] | None = None,
        state_rate_hz: float = 50.0,
        max_state_wall_hz: float | None = None,
        state_batch: int = 1,
        settle_tolerance: float = 2e-3,
        max_settle_s: float = 1.0,
        gripper_timeout_s: float = 1.5,
    ) -> None:
        self.world = world
        self.on_state = on_state
        self.state_period = 1.0 / state_rate_hz
        self.state_wall_period = 0.0 if max_state_wall_hz is None else 1.0 / max_state_wall_hz
        self._next_state_wall = 0.0
        self.state_batch = state_batch
        self._batch: _StateBatch | None = None
        self.settle_tolerance = settle_tolerance
        self.max_settle_s = max_settle_s
        self.gripper_timeout_s = gripper_timeout_s
        self._stop = threading.Event()
        self._index: _ModelIndex | None = None
        self._indexed_model: mujoco.MjModel | None = None
        self._steps_to_state = 0  # physics steps until the next state is due
        self._state_period_steps = 1  # physics steps per state (set with the model's timestep)

    # -- the Robot interface ------------------------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        return self.world.data.qpos[self._ids.arm_qpos].copy()

    @_sends_batched_states
    def follow_trajectory(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Track positions (K, 6) at times (K,) s from now; returns after the arm settles on the end.

        Before times[0] the targets move from the current command to positions[0].
        """
        model, data, ids = self.world.model, self.world.data, self._ids
        times = np.asarray(times, dtype=float)
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 6 or len(times) != len(positions):
            raise TwinError(f"trajectory must be K times and K x 6 joints; got {times.shape}, "
                            f"{positions.shape}")
        self._stop.clear()
        if times[0] > 0:
            times = np.concatenate([[0.0], times])
            positions = np.vstack([data.ctrl[ids.arm_actuators][None, :], positions])
        dt = model.opt.timestep
        step_times = np.arange(1, int(np.ceil(times[-1] / dt)) + 1) * dt
        targets = np.column_stack([np.interp(step_times, times, positions[:, j]) for j in range(6)])
        for target in targets:
            if self._stop.is_set():
                self._hold_here()
                return
            data.ctrl[ids.arm_actuators] = target
            self._step()
        self._settle(positions[-1])

    def stop(self) -> None:
        """Abort the motion in progress (the arm holds where it is); the next command moves again."""
        self._stop.set()

    @_sends_batched_states
    def gripper_open(self) -> None:
        ids = self._ids
        self.world.model.actuator_forcerange[ids.gripper_actuator] = ids.gripper_forcerange
        self.world.model.opt.noslip_iterations = 0
        self._drive_jaws(ids.gripper_open_ctrl)

    @_sends_batched_states
    def gripper_close(self, force: float = 1.0) -> float:
        if not 0.0 < force <= 1.0:
            raise TwinError(f"gripper force level {force!r} is not in (0, 1]")
        ids = self._ids
        self.world.model.actuator_forcerange[ids.gripper_actuator] = ids.gripper_forcerange * force
        self._drive_jaws(ids.gripper_closed_ctrl)
        width = self.gripper_width()
        holding = width > jaw_gap(ids.gripper_closed_ctrl) + HELD_GAP_M
        self.world.model.opt.noslip_iterations = HOLD_NOSLIP_ITERATIONS if holding else 0
        return width

    def gripper_width(self) -> float:
        ids = self._ids
        return ids.gap(float(self.world.data.qpos[ids.jaw_qpos].sum()) / len(ids.jaw_qpos))  # np.mean: ~5x

    # -- helpers ---------------------------------------------------------------------------------------

    @property
    def _ids(self) -> _ModelIndex:
        """Addresses for the world's current model (a world reset may recompile it)."""
        if self._indexed_model is not self.world.model:
            self._index = _ModelIndex(self.world)
            self._indexed_model = self.world.model
            self._steps_to_state = 0  # a new scene: its first state at its first step
            steps = self.state_period / self.world.model.opt.timestep
            self._state_period_steps = max(1, math.ceil(steps - 1e-9))
        assert self._index is not None
        return self._index

    def commanded_positions(self) -> np.ndarray:
        """The actuator targets now (the 'ghost' arm)."""
        return self.world.data.ctrl[self._ids.arm_actuators].copy()

    def _step(self) -> None:
        mujoco.mj_step(self.world.model, self.world.data)
        # physics steps are counted down to the next state, not compared with the sim's clock: that
        # comparison cost every step ~0.7 us, ~2.5 % of a motion's time
        self._steps_to_state -= 1
        if self._steps_to_state <= 0:
            self._state_due()

    def _state_due(self) -> None:
        """A state is due by simulated time: publish it unless the wall-clock limit says not yet
        (a live viewer needs ~45 Hz, not the sim's ~1000 Hz; then look again a few steps later)."""
        if self.on_state is None:
            self._steps_to_state = self._state_period_steps
            return
        now = time.monotonic()
        if now < self._next_state_wall:
            self._steps_to_state = WALL_RECHECK_STEPS
            return
        self._steps_to_state = self._state_period_steps
        self._next_state_wall = now + self.state_wall_period
        self._publish_state()

    def _publish_state(self) -> None:
        """Send one JointStateEvent now, or add the state to the batch (state_batch > 1)."""
        if self.on_state is None:
            return
        if self.state_batch > 1:
            self._add_to_batch()
            return
        self.on_state(
            JointStateEvent(
                time=float(self.world.data.time),
                measured=self.joint_positions(),
                commanded=self.commanded_positions(),
                gripper_width=self.gripper_width(),
                object_poses=self.world.object_poses(),
            )
        )

    def _add_to_batch(self) -> None:
        ids = self._ids
        if self._batch is None or self._batch.index is not ids:  # a new scene: a batch of its own
            self._send_batched_states()
            self._batch = _StateBatch(self.state_batch, ids, self.world.model)
        self._batch.add(self.world.model, self.world.data)
        if self._batch.full:
            self._send_batched_states()

    def _send_batched_states(self) -> None:
        """Send the states batched so far as one JointStateColumns (nothing when there are none)."""
        if self._batch is None or self._batch.count == 0 or self.on_state is None:
            return
        self.on_state(self._batch.take_columns())

    def _settle(self, target: np.ndarray) -> None:
        """Hold the final target until the joints are within tolerance and nearly still."""
        data, ids = self.world.data, self._ids
        deadline = data.time + self.max_settle_s
        while data.time < deadline and not self._stop.is_set():
            error = np.max(np.abs(data.qpos[ids.arm_qpos] - target))
            speed = np.max(np.abs(data.qvel[ids.arm_dof]))
            if error < self.settle_tolerance and speed < 0.02:
                return
            self._step()

    def _hold_here(self) -> None:
        data, ids = self.world.data, self._ids
        data.ctrl[ids.arm_actuators] = data.qpos[ids.arm_qpos]

    def _drive_jaws(self, ctrl: float) -> None:
        """Command the jaws and step until they stop moving (on an object or at the end stop)."""
        data, ids = self.world.data, self._ids
        data.ctrl[ids.gripper_actuator] = ctrl
        start = data.time
        still_since: float | None = None
        while data.time - start < self.gripper_timeout_s and not self._stop.is_set():
            self._step()
            moving = np.max(np.abs(data.qvel[ids.jaw_dof])) > 2e-3
            if moving or data.time - start < 0.05:
                still_since = None
            elif still_since is None:
                still_since = data.time
            elif data.time - still_since >= 0.05:
                return
