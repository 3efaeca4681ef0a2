"""The emulator's own physical cell: a SimWorld stepped in real time, its arm driven by actuators.

It is the "real" cell as far as the driver can tell, and deliberately not identical to the twin:
the camera sits a little off the pose the twin is configured with (the twin must calibrate, not be
told) and object friction is slightly different. The physics thread steps MuJoCo at wall-clock pace;
every step it asks the controller for the joint setpoint and feeds it to the arm's position
actuators, so the arm really moves (and really pushes and grasps objects) through physics. Joint
and gripper read-outs are snapshots swapped in after each step, so request threads never touch
MuJoCo and never wait on the physics thread.
"""

# ruff: noqa: E402  (MUJOCO_GL must be set before mujoco is first imported)
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import logging
import queue
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.config import CellConfig, rotation_from_rpy
from twin.description import JAW_TRAVEL, jaw_gap
from twin.errors import TwinError
from twin.real import hrss_protocol as hp
from twin.types import RGBDFrame

log = logging.getLogger(__name__)

JAW_MOVING_SPEED = 2e-3  # m/s: jaws slower than this (after the first 50 ms) have stopped
MAX_STEPS_PER_TICK = 100  # physics catch-up bound; beyond it the emulator runs slower than real time


@dataclass(frozen=True)
class CellDifferences:
    """How the emulator's cell differs from the twin's configuration (the twin is not told)."""

    camera_shift_m: tuple[float, float, float] = (0.004, -0.003, 0.002)
    camera_tilt_deg: tuple[float, float, float] = (0.4, -0.3, 0.5)
    friction_scale: float = 1.1


def _board_on_gripper():
    """The SimWorld extra_spec that adds the calibration board at its nominal mount on the flange."""
    from calibration.board import BoardSpec
    from calibration.pose_plan import nominal_board_mount
    from calibration.sim_rig import add_board_body

    board = BoardSpec()
    mount = nominal_board_mount(board)
    return lambda spec: add_board_body(spec, board, mount)


def _quat_from_matrix(rotation: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation).ravel())
    return quat


class EmulatedCell:
    """A SimWorld (scene from a scenario) with the differences applied, stepped by its own thread."""

    def __init__(
        self,
        config: CellConfig,
        scenario: str,
        seed: int,
        differences: CellDifferences,
        camera: bool = True,
        camera_noise: bool = True,
        board: bool = False,
    ) -> None:
        """`board`: mount the ChArUco board `twin calibrate` expects (calibration.board.BoardSpec's
        defaults) on the gripper at its nominal mount, so `twin calibrate --mode real` can be
        rehearsed against the emulator; the board's body then rides on the flange like the twin rig's."""
        from twin.scenarios import get_scenario
        from twin.sim.world import SimWorld

        self.config = config
        self.differences = differences
        self.world = SimWorld(config, seed=seed, extra_spec=_board_on_gripper() if board else None)
        self.world.reset(get_scenario(scenario), seed)
        self._apply_differences()
        model, world = self.world.model, self.world
        self._arm_qpos = world.arm_qpos_adr
        self._arm_actuators = world.arm_actuator_ids
        self._gripper = world.gripper_actuator_id
        self._jaw_qpos = world.jaw_qpos_adr
        self._jaw_dof = np.array([model.jnt_dofadr[model.joint(n).id] for n in ("jaw_left", "jaw_right")])
        self._grip_forcerange = model.actuator_forcerange[self._gripper].copy()
        self._jaw_open, self._jaw_closed = model.actuator_ctrlrange[self._gripper, ::-1]
        self.joint_lower = model.jnt_range[world.arm_joint_ids, 0].copy()
        self.joint_upper = model.jnt_range[world.arm_joint_ids, 1].copy()
        self.world.data.ctrl[self._arm_actuators] = self.world.data.qpos[self._arm_qpos]
        self._camera = None
        if camera:
            from twin.sim.camera import SimCamera

            self._camera = SimCamera(self.world, noise=camera_noise, seed=seed)
        self._tool0 = model.site("tool0").id
        self._tool_pose = np.eye(4)
        self._snapshot_tool_pose()
        self._measured = self.world.data.qpos[self._arm_qpos].copy()
        self._setpoint = self._measured.copy()
        self._gripper_request: tuple[float, float, float] | None = None  # (ctrl, force, m/s)
        self._gripper_since = 0.0
        self._jaw_target = float(self.world.data.ctrl[self._gripper])
        self._jaw_rate = 0.0
        self._gripper_snapshot = (self._jaw_gap(), hp.GripperMotion.STOPPED)
        self._renders: queue.Queue[tuple[threading.Event, list]] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.failure: str | None = None
        self.lag_s = 0.0  # how far simulated time fell behind wall time (dropped, not caught up)

    def _apply_differences(self) -> None:
        """Move the camera and scale object friction in the compiled model."""
        model, diff = self.world.model, self.differences
        cam = model.camera("d415").id
        model.cam_pos[cam] += np.asarray(diff.camera_shift_m)
        base = np.zeros(9)
        mujoco.mju_quat2Mat(base, model.cam_quat[cam])
        tilted = rotation_from_rpy(np.radians(diff.camera_tilt_deg)) @ base.reshape(3, 3)
        model.cam_quat[cam] = _quat_from_matrix(tilted)
        object_bodies = set(self.world.object_body_ids.values())
        for geom in range(model.ngeom):
            if model.geom_bodyid[geom] in object_bodies:
                model.geom_friction[geom, 0] *= diff.friction_scale
        mujoco.mj_forward(model, self.world.data)

    # --- the Plant the controller reads -----------------------------------------------------------

    def measured_joints(self) -> np.ndarray:
        return self._measured.copy()

    def tool_pose(self) -> np.ndarray:
        """4x4 pose of the tool0 site in the Base (= MuJoCo world) frame, as of the last step."""
        return self._tool_pose.copy()

    def gripper_command(self, action: hp.GripperAction, force_pct: int, speed_mm_s: int) -> None:
        """Drive the jaws toward open/closed at `speed_mm_s` per jaw with the force level's limit."""
        ctrl = self._jaw_open if action == hp.GripperAction.OPEN else self._jaw_closed
        force = 1.0 if action == hp.GripperAction.OPEN else force_pct / 100.0
        self._gripper_request = (float(ctrl), force, speed_mm_s / 1000.0)
        self._gripper_snapshot = (self._gripper_snapshot[0], hp.GripperMotion.MOVING)

    def gripper_state(self) -> tuple[float, hp.GripperMotion]:
        return self._gripper_snapshot

    def _jaw_gap(self) -> float:
        opening = float(np.mean(self.world.data.qpos[self._jaw_qpos]))
        return float(jaw_gap(min(max(opening, 0.0), JAW_TRAVEL)))  # contacts overshoot by ~1e-9 m

    # --- camera -----------------------------------------------------------------------------------

    def render(self, timeout_s: float = 2.0) -> RGBDFrame:
        """A frame rendered by the physics thread (which owns the GL context) between steps."""
        if self._camera is None:
            raise RuntimeError("this emulator runs without a camera")
        done, slot = threading.Event(), []
        self._renders.put((done, slot))
        if not done.wait(timeout_s):
            raise TimeoutError("the emulator's physics thread did not render in time")
        if isinstance(slot[0], Exception):
            raise slot[0]
        return slot[0]

    def object_poses(self) -> dict[str, np.ndarray]:
        """Object poses now (read from the physics thread's last step; for tests and logs)."""
        return self.world.object_poses()

    # --- the physics thread -----------------------------------------------------------------------

    def start(self, controller, timeout_s: float = 30.0) -> None:
        """Start the physics thread; return once its camera has rendered a first frame.

        Building MuJoCo's GL context holds the GIL (MjrContext: ~60 ms idle, ~460 ms while the disk
        writes back a fresh venv), which would starve the command threads past the driver's 0.4 s
        reply timeout if it happened at a client's first camera request. Raises if the set-up fails.
        """
        ready = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(controller, ready), name="emulator-physics", daemon=True
        )
        self._thread.start()
        if not ready.wait(timeout_s):
            self.stop()
            raise TwinError(f"the emulated cell did not start within {timeout_s:g} s")
        if self.failure is not None:
            raise TwinError(f"the emulated cell did not start: {self.failure}")

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self, controller, ready: threading.Event) -> None:
        try:
            if self._camera is not None:
                self._camera.read()  # the GL set-up, in the thread that owns the context
        except Exception as error:
            self.failure = f"camera failed: {error}"
            return
        finally:
            ready.set()
        try:
            self._loop(controller)
        except Exception as error:  # the cell is dead: the server sees `failure` and drops every link
            log.exception("emulator physics failed")
            self.failure = f"physics failed: {error}"

    def _loop(self, controller) -> None:
        model, data = self.world.model, self.world.data
        dt = model.opt.timestep
        wall0, sim0 = time.monotonic(), data.time
        while not self._stop.is_set():
            target = sim0 + (time.monotonic() - wall0)
            steps = 0
            while data.time < target and steps < MAX_STEPS_PER_TICK:
                self._step(controller, model, data)
                steps += 1
            if target - data.time > 0.05:  # cannot keep up: run slower than real time, say so
                self.lag_s += target - data.time
                wall0, sim0 = time.monotonic(), data.time
            self._serve_renders()
            self._stop.wait(dt)

    def _step(self, controller, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        request = self._gripper_request
        if request is not None:
            self._gripper_request = None
            self._jaw_target, force, self._jaw_rate = request
            model.actuator_forcerange[self._gripper] = self._grip_forcerange * force
            self._gripper_since = data.time
        ctrl = float(data.ctrl[self._gripper])
        ramping = ctrl != self._jaw_target
        if ramping:  # the jaw setpoint travels at the commanded speed
            step = self._jaw_rate * model.opt.timestep
            data.ctrl[self._gripper] = ctrl + float(np.clip(self._jaw_target - ctrl, -step, step))
        self._setpoint = controller.tick(data.time, self._measured)
        data.ctrl[self._arm_actuators] = self._setpoint
        mujoco.mj_step(model, data)
        self._measured = data.qpos[self._arm_qpos].copy()
        self._snapshot_tool_pose()
        # Moving is what the jaws do, not where the setpoint is: jaws closed on an object stop against
        # it while the setpoint ramps on to "closed", and a gripper reports that as stopped (holding).
        # The threshold stays under the commanded speed, so slow free jaws still count as moving.
        jaw_speed = float(np.max(np.abs(data.qvel[self._jaw_dof])))
        threshold = min(JAW_MOVING_SPEED, 0.5 * self._jaw_rate) if self._jaw_rate > 0 else JAW_MOVING_SPEED
        moving = data.time - self._gripper_since < 0.05 or jaw_speed > threshold
        if self._gripper_request is None:
            motion = hp.GripperMotion.MOVING if moving else hp.GripperMotion.STOPPED
            self._gripper_snapshot = (self._jaw_gap(), motion)

    def _snapshot_tool_pose(self) -> None:
        data = self.world.data
        pose = np.eye(4)
        pose[:3, :3] = data.site_xmat[self._tool0].reshape(3, 3)
        pose[:3, 3] = data.site_xpos[self._tool0]
        self._tool_pose = pose

    def _serve_renders(self) -> None:
        while True:
            try:
                done, slot = self._renders.get_nowait()
            except queue.Empty:
                return
            try:
                slot.append(self._camera.read())
            except Exception as error:  # handed to the requesting thread, which reports it
                slot.append(error)
            done.set()
