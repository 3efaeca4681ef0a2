"""The emulated HRSS controller's state machine: modes, servo, override, alarms, motion queue.

It answers decoded commands with (result, payload) exactly as hrss-protocol.md describes, and
refuses what a controller refuses: motion unless HRSS is in EXT mode, operation mode Auto, servo on
and no alarm; targets outside its own joint limits; a full motion register. Alarms stop motion and
switch the servo off, as an alarm does on the real cell. The physics thread calls `tick` every step
for the setpoint the arm's actuators track; `motion_state` reports what HRSDK would.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from twin.poses import matrix_to_xyzabc
from twin.real import hrss_protocol as hp
from twin.real.emulator.trajectory import ArmLimits, MotionQueue
from twin.real.hrss_protocol import CommandId, MotionState, ProtocolAssumptions, Result

SETTLE_TOLERANCE_RAD = np.radians(0.05)
SETTLE_TIMEOUT_S = 1.0
SERVO_SETTLE_S = 0.1  # HRSDK: motion sent sooner than this after servo on is refused


class Plant(Protocol):
    """What the controller needs from the physical arm (the emulator's MuJoCo cell)."""

    def measured_joints(self) -> np.ndarray: ...

    def tool_pose(self) -> np.ndarray: ...

    def gripper_command(self, action: hp.GripperAction, force_pct: int, speed_mm_s: int) -> None: ...

    def gripper_state(self) -> tuple[float, hp.GripperMotion]: ...


class EmulatedController:
    """One controller shared by every connection; thread-safe (a lock around all state)."""

    def __init__(
        self,
        plant: Plant,
        limits: ArmLimits,
        joint_lower: np.ndarray,
        joint_upper: np.ndarray,
        assumptions: ProtocolAssumptions | None = None,
        hrss_mode: hp.HrssMode = hp.HrssMode.EXT,
        version: str = "HRSS 3.3.29 twin-emulator",
        operator_level: int | None = None,
    ) -> None:
        self.plant = plant
        self.assumptions = assumptions or ProtocolAssumptions()
        self.lower = np.asarray(joint_lower, dtype=float)
        self.upper = np.asarray(joint_upper, dtype=float)
        self.version = version
        self.lock = threading.RLock()
        self.queue = MotionQueue(limits, spline_time_is_segment=self.assumptions.spline_time_is_segment)
        self.hrss_mode = int(hrss_mode)
        self.operation_mode = int(hp.OperationMode.MANUAL)
        self.servo = False
        self.servo_on_at = -np.inf
        self.alarms: list[hp.Alarm] = []
        self.log_level = 0
        # None: every client is an operator. Else operator commands need GetPermissions(operator_level)
        # first (one controller state for all connections: the emulator does not track observers).
        self.operator_level = operator_level
        self.operator = operator_level is None
        self._settled = True
        self.on_alarm: Callable[[hp.Alarm], None] | None = None
        self._handlers: dict[int, Callable[[Sequence[int]], tuple[int, list[int]]]] = {
            CommandId.GET_PERMISSIONS: self._get_permissions,
            CommandId.SET_LOG_LEVEL: self._set_log_level,
            CommandId.GET_ROBOT_VERSION: lambda p: (Result.OK, hp.string_payload(self.version)),
            CommandId.GET_HRSS_MODE: lambda p: (Result.OK, [self.hrss_mode]),
            CommandId.SET_ROBOT_MODE: self._set_operation_mode,
            CommandId.GET_ROBOT_MODE: lambda p: (Result.OK, [self.operation_mode]),
            CommandId.SET_SERVO_AMP: self._set_servo,
            CommandId.GET_SERVO_AMP: lambda p: (Result.OK, [1 if self.servo else 0]),
            CommandId.SET_PTP_SPEED: self._set_ptp_speed,
            CommandId.GET_PTP_SPEED: lambda p: (Result.OK, [int(self.queue.ptp_speed_pct)]),
            CommandId.SET_OVERRIDE_RATIO: self._set_override,
            CommandId.GET_OVERRIDE_RATIO: lambda p: (Result.OK, [int(self.queue.override_pct)]),
            CommandId.GET_ERROR_CODE: self._get_alarms,
            CommandId.CONTROLLER_RESET: self._reset,
            CommandId.GET_ACTUAL_POSITION: self._get_position,
            CommandId.GET_MOTION_STATE: lambda p: (Result.OK, [self.motion_state()]),
            CommandId.MOTION_ABORT: self._abort,
            self.assumptions.gripper_command_id: self._gripper_command,
            self.assumptions.gripper_state_id: self._gripper_state,
        }
        for motion_id in hp.MOTION_COMMANDS:
            self._handlers[motion_id] = lambda p, cmd=motion_id: self._motion(cmd, p)

    # --- the command port ------------------------------------------------------------------------

    def handle(self, cmd_id: int, params: Sequence[int]) -> tuple[int, bytes]:
        """(result, reply frame) for one request; unknown ids get FUNCTION_FAULT."""
        handler = self._handlers.get(cmd_id)
        if handler is None:
            result, payload = Result.FUNCTION_FAULT, []
        elif cmd_id in hp.OPERATOR_COMMANDS and not self.operator:
            result, payload = Result.NOT_ALLOWED_IN_MODE, []
        else:
            with self.lock:
                result, payload = handler(params)
        length = None  # data[0] = payload words, except where its unit is an assumption (spec 7.5)
        if cmd_id == CommandId.GET_ERROR_CODE:
            length = len(payload) // 4 * self.assumptions.alarm_length_per_record
        return result, hp.encode_reply(cmd_id, result, payload, length)

    def _get_permissions(self, params: Sequence[int]) -> tuple[int, list[int]]:
        if self.operator_level is not None:
            self.operator = params[0] == self.operator_level
        return Result.OK, []

    def _set_log_level(self, params: Sequence[int]) -> tuple[int, list[int]]:
        if params[0] > 4:
            return Result.BAD_PARAMETER, []
        self.log_level = params[0]
        return Result.OK, []

    def _set_operation_mode(self, params: Sequence[int]) -> tuple[int, list[int]]:
        if params[0] not in (hp.OperationMode.MANUAL, hp.OperationMode.AUTO):
            return Result.BAD_PARAMETER, []
        if params[0] != self.operation_mode:
            self.operation_mode = params[0]
            self.queue.override_pct = 10.0  # HRSDK: switching mode resets override to 10 %
        return Result.OK, []

    def _set_servo(self, params: Sequence[int]) -> tuple[int, list[int]]:
        on = params[0] == 1
        if on and self.alarms:
            return Result.NOT_ACCEPTED_IN_STATE, []
        if on and not self.servo:
            self.servo_on_at = time.monotonic()  # wall clock, as a controller keeps it
        if not on:
            self._stop_motion()
        self.servo = on
        return Result.OK, []

    def _set_ptp_speed(self, params: Sequence[int]) -> tuple[int, list[int]]:
        if self.operation_mode != hp.OperationMode.AUTO:
            return Result.NOT_ALLOWED_IN_MODE, []  # HRSDK: no speed changes in Manual
        if not 1 <= params[0] <= 100:
            return Result.BAD_PARAMETER, []
        self.queue.ptp_speed_pct = float(params[0])
        return Result.OK, []

    def _set_override(self, params: Sequence[int]) -> tuple[int, list[int]]:
        if not 1 <= params[0] <= 100:
            return Result.BAD_PARAMETER, []
        self.queue.override_pct = float(params[0])
        return Result.OK, []

    def _get_alarms(self, params: Sequence[int]) -> tuple[int, list[int]]:
        words = [w for alarm in self.alarms[:20] for w in hp.alarm_record_words(alarm)]
        return Result.OK, words

    def _reset(self, params: Sequence[int]) -> tuple[int, list[int]]:
        self.alarms.clear()
        return Result.OK, []

    def _get_position(self, params: Sequence[int]) -> tuple[int, list[int]]:
        if params[0] == 0:  # Cartesian: the tool frame (HIWIN tool0) in the Base frame
            xyz_mm, abc_deg = matrix_to_xyzabc(self.plant.tool_pose())
            return Result.OK, hp.pose_payload(xyz_mm, abc_deg, self.assumptions)
        if params[0] != 1:
            return Result.BAD_PARAMETER, []  # tool and external spaces are not emulated
        q_deg = np.degrees(self.plant.measured_joints())
        return Result.OK, hp.int32_list_words([hp.deg_to_mdeg(v) for v in q_deg])

    def _abort(self, params: Sequence[int]) -> tuple[int, list[int]]:
        self._stop_motion()
        return Result.OK, []

    def _motion(self, cmd_id: int, params: Sequence[int]) -> tuple[int, list[int]]:
        if self.hrss_mode != hp.HrssMode.EXT or self.operation_mode != hp.OperationMode.AUTO:
            return Result.NOT_ALLOWED_IN_MODE, []
        if not self.servo or time.monotonic() - self.servo_on_at < SERVO_SETTLE_S:
            return Result.SERVO_OFF, []
        if self.alarms:
            return Result.NOT_ACCEPTED_IN_STATE, []
        try:
            request = hp.parse_motion_request(cmd_id, params, self.assumptions)
        except ValueError:
            return Result.BAD_PARAMETER, []
        target = np.radians(request.joints_deg)
        if np.any(target < self.lower - 1e-6) or np.any(target > self.upper + 1e-6):
            return Result.BAD_PARAMETER, []
        if request.ratio_pct is not None and not 0 < request.ratio_pct <= 100:
            return Result.BAD_PARAMETER, []
        if request.kind == "spline" and not (request.time_s or 0) > 0:
            return Result.BAD_PARAMETER, []
        if not self.queue.push(request):
            return Result.MOTION_REGISTER_FULL, []
        self._settled = False
        return Result.OK, []

    def _gripper_command(self, params: Sequence[int]) -> tuple[int, list[int]]:
        action, force_pct, speed_mm_s = params[0], params[1], params[2]
        if action not in (hp.GripperAction.OPEN, hp.GripperAction.CLOSE) or not 1 <= force_pct <= 100:
            return Result.BAD_PARAMETER, []
        if not 1 <= speed_mm_s <= 80:  # the XEG-32's speed range
            return Result.BAD_PARAMETER, []
        if self.alarms or not self.servo:
            return Result.NOT_ACCEPTED_IN_STATE, []
        self.plant.gripper_command(hp.GripperAction(action), int(force_pct), int(speed_mm_s))
        return Result.OK, []

    def _gripper_state(self, params: Sequence[int]) -> tuple[int, list[int]]:
        width, motion = self.plant.gripper_state()
        return Result.OK, hp.gripper_state_payload(width, motion)

    # --- the arm ---------------------------------------------------------------------------------

    def _stop_motion(self) -> None:
        self.queue.abort(self.plant.measured_joints())

    def abort(self) -> None:
        """Stop motion now (a client disconnect does this, as HRSDK documents)."""
        with self.lock:
            self._stop_motion()

    def raise_alarm(self, alarm: hp.Alarm) -> None:
        """An alarm: motion stops, servo goes off, motion is refused until ControllerReset."""
        with self.lock:
            self.alarms.append(alarm)
            self._stop_motion()
            self.servo = False
        if self.on_alarm is not None:
            self.on_alarm(alarm)

    def tick(self, t: float, measured: np.ndarray) -> np.ndarray:
        """The joint setpoint for time t (called by the physics thread every step)."""
        with self.lock:
            setpoint = self.queue.setpoint(t, measured)
            if not self.queue.busy and not self._settled:
                finished = self.queue.finished_at if self.queue.finished_at is not None else t
                error = float(np.max(np.abs(measured - setpoint)))
                self._settled = error < SETTLE_TOLERANCE_RAD or t - finished > SETTLE_TIMEOUT_S
            return setpoint

    def motion_state(self) -> int:
        with self.lock:
            if not self.servo:
                return MotionState.SERVER_OFF
            if self.queue.executing:
                return MotionState.RUNNING
            if self.queue.busy:
                return MotionState.QUEUED
            return MotionState.IDLE if self._settled else MotionState.RUNNING

    def status_text(self) -> str:
        """The 4702 status-change event text (a subset of what HRSDK lists)."""
        with self.lock:
            q = np.degrees(self.plant.measured_joints())
            return (
                f"hrss_mode={self.hrss_mode};operation_mode={self.operation_mode};"
                f"override_ratio={int(self.queue.override_pct)};motor_state={int(self.servo)};"
                f"alarm_count={len(self.alarms)};motion_status={self.motion_state()};"
                f"joint={','.join(f'{v:.3f}' for v in q)}"
            )
