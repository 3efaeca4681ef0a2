"""HIWIN's own SDK (libHRSDK.so) behind the `Robot` interface, for users who have a copy.

The library is proprietary and never shipped: `HRSDKRobot(library_path=...)` loads the user's file
with ctypes. Signatures follow HIWIN's public header HRSDK.h (`HROBOT` is an int handle; joints and
poses are double[6] in degrees / mm; calls return 0 on success or an HRSDK error code). The gripper
goes through the SDK's digital outputs (pins are settings) and its jaw width through
`eg_get_status_position`; that its position text is the jaw stroke in millimetres is an assumption
(no public source says), kept as a setting.

Every motion is checked against the cell's safety limits before it is handed to the library, the
override ratio is capped, and a failed read raises instead of returning zeros.
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.errors import SafetyError, TwinError

EXT_MODE = 3  # get_hrss_mode: 0 T1, 1 AUT, 2 T2, 3 EXT
AUTO_OPERATION = 1
CONTROLLER_LEVEL = 1  # open_connection level: 0 monitor (observer), 1 controller (operator)
MOTION_IDLE = 1  # get_motion_state: 1 idle, 2 running, 3 hold, 4 delay, 5 wait
MAX_ALARMS = 20

_DOUBLE6 = ctypes.c_double * 6


class HRSDKError(TwinError):
    """A call into libHRSDK failed; the message names the call and the code it returned."""


@dataclass(frozen=True)
class HRSDKGripperSettings:
    """How the XEG-32 is wired to the controller: one output closes it (off opens it), one selects
    the high force level. Site settings and assumptions, not facts of the protocol."""

    close_output: int = 1
    high_force_output: int = 2
    settle_s: float = 0.6  # XEG-32 stroke 32 mm at >= 60 mm/s
    position_offset_mm: float = 1.0  # gap = reported stroke + this (the jaws never meet: 1 mm closed)


def _signatures(lib: ctypes.CDLL) -> None:
    handle, intp, dbl6 = ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
    table = {
        "open_connection": ([ctypes.c_char_p, ctypes.c_int, ctypes.c_void_p], ctypes.c_int),
        "disconnect": ([handle], ctypes.c_int),
        "get_hrss_mode": ([handle], ctypes.c_int),
        "get_motor_state": ([handle], ctypes.c_int),
        "set_operation_mode": ([handle, ctypes.c_int], ctypes.c_int),
        "set_override_ratio": ([handle, ctypes.c_int], ctypes.c_int),
        "get_override_ratio": ([handle], ctypes.c_int),
        "get_current_joint": ([handle, dbl6], ctypes.c_int),
        "ptp_axis": ([handle, ctypes.c_int, dbl6], ctypes.c_int),
        "get_motion_state": ([handle], ctypes.c_int),
        "motion_abort": ([handle], ctypes.c_int),
        "get_alarm_code": ([handle, intp, ctypes.POINTER(ctypes.c_uint64)], ctypes.c_int),
        "set_digital_output": ([handle, ctypes.c_int, ctypes.c_bool], ctypes.c_int),
        "eg_get_status_position": (
            [
                handle,
                intp,
                ctypes.POINTER(ctypes.c_bool),
                ctypes.c_char_p,
                ctypes.c_char_p,
                ctypes.POINTER(ctypes.c_bool),
            ],
            ctypes.c_int,
        ),
    }
    for name, (argtypes, restype) in table.items():
        try:
            function = getattr(lib, name)
        except AttributeError:
            raise HRSDKError(f"{lib._name} has no function {name}: not an HRSDK library") from None
        function.argtypes, function.restype = argtypes, restype


class HRSDKRobot:
    """The RA605 + XEG-32 through libHRSDK. `safety` is a twin.safety.SafetyLimits."""

    def __init__(
        self,
        library_path: str | Path,
        host: str,
        safety,
        max_override_pct: float,
        gripper: HRSDKGripperSettings | None = None,
        motion_timeout_s: float = 60.0,
    ) -> None:
        path = Path(library_path)
        if not path.is_file():
            raise HRSDKError(f"HRSDK library {path} does not exist (point --hrsdk at your libHRSDK.so)")
        try:
            self._lib = ctypes.CDLL(str(path))
        except OSError as error:
            raise HRSDKError(f"cannot load HRSDK library {path}: {error}") from None
        _signatures(self._lib)
        self._safety = safety
        self._gripper = gripper or HRSDKGripperSettings()
        self._motion_timeout_s = motion_timeout_s
        self._handle = self._lib.open_connection(host.encode(), CONTROLLER_LEVEL, None)
        if self._handle < 0:
            raise HRSDKError(f"open_connection({host!r}) failed with {self._handle}")
        self._require_ready()
        self._check("set_operation_mode", self._lib.set_operation_mode(self._handle, AUTO_OPERATION))
        override = int(max(1, min(100, max_override_pct)))
        self._check("set_override_ratio", self._lib.set_override_ratio(self._handle, override))

    def _check(self, call: str, code: int) -> None:
        if code != 0:
            raise HRSDKError(f"HRSDK {call} returned error {code}")

    def alarms(self) -> list[int]:
        count, codes = ctypes.c_int(0), (ctypes.c_uint64 * MAX_ALARMS)()
        self._check("get_alarm_code", self._lib.get_alarm_code(self._handle, ctypes.byref(count), codes))
        return [int(codes[i]) for i in range(min(count.value, MAX_ALARMS))]

    def _require_ready(self) -> None:
        mode = self._lib.get_hrss_mode(self._handle)
        if mode != EXT_MODE:
            raise HRSDKError(
                f"controller is in HRSS mode {mode}, not EXT (3): switch it to EXT on the pendant"
            )
        if self._lib.get_motor_state(self._handle) != 1:
            raise HRSDKError("servo is off: switch the motors on before moving")
        alarms = self.alarms()
        if alarms:
            raise HRSDKError("controller alarms active: " + ", ".join(f"0x{code:x}" for code in alarms))

    def joint_positions(self) -> np.ndarray:
        joints = _DOUBLE6()
        self._check("get_current_joint", self._lib.get_current_joint(self._handle, joints))
        return np.radians(np.array(joints[:], dtype=float))

    def follow_trajectory(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Checked as a whole first; then each waypoint is a PTP move (smoothing on) and the call
        returns when the controller reports idle. Any failure aborts the motion."""
        positions = np.asarray(positions, dtype=float)
        self._safety.check_joint_trajectory(np.asarray(times, dtype=float), positions,
                                            q_start=self.joint_positions())
        self._require_ready()
        try:
            for waypoint in positions:
                target = _DOUBLE6(*np.degrees(waypoint))
                self._check("ptp_axis", self._lib.ptp_axis(self._handle, 1, target))
            self._wait_idle()
        except BaseException:
            self.stop()
            raise

    def _wait_idle(self) -> None:
        deadline = time.monotonic() + self._motion_timeout_s
        while self._lib.get_motion_state(self._handle) != MOTION_IDLE:
            alarms = self.alarms()
            if alarms:
                raise HRSDKError("alarm during motion: " + ", ".join(f"0x{code:x}" for code in alarms))
            if time.monotonic() > deadline:
                raise HRSDKError(f"motion did not finish within {self._motion_timeout_s} s")
            time.sleep(0.01)

    def stop(self) -> None:
        self._lib.motion_abort(self._handle)

    def gripper_open(self) -> None:
        self._set_output(self._gripper.close_output, False)
        time.sleep(self._gripper.settle_s)

    def gripper_close(self, force: float = 1.0) -> float:
        if not 0.0 < force <= 1.0:
            raise SafetyError(f"gripper force {force}: expected a level in (0, 1]")
        self._set_output(self._gripper.high_force_output, force > 0.7)
        self._set_output(self._gripper.close_output, True)
        time.sleep(self._gripper.settle_s)
        return self.gripper_width()

    def _set_output(self, index: int, value: bool) -> None:
        self._check(f"set_digital_output({index})", self._lib.set_digital_output(self._handle, index, value))

    def gripper_width(self) -> float:
        kind, detecting, connected = ctypes.c_int(0), ctypes.c_bool(False), ctypes.c_bool(False)
        status, position = ctypes.create_string_buffer(256), ctypes.create_string_buffer(256)
        self._check(
            "eg_get_status_position",
            self._lib.eg_get_status_position(
                self._handle,
                ctypes.byref(kind),
                ctypes.byref(detecting),
                status,
                position,
                ctypes.byref(connected),
            ),
        )
        if not connected.value:
            raise HRSDKError("electric gripper is not connected to the controller")
        text = position.value.decode(errors="replace").strip()
        try:
            return (float(text) + self._gripper.position_offset_mm) / 1000.0
        except ValueError:
            raise HRSDKError(f"gripper position {text!r}: expected millimetres") from None

    def close(self) -> None:
        self._lib.disconnect(self._handle)
