"""`HRSSRobot`: the real RA605 + XEG-32 behind twin.interfaces.Robot, over the HRSS protocol.

Every motion is checked with twin.safety (joint limits, speed caps, tool box, link floor) BEFORE a
single frame is sent, from the measured joints; a refused motion never reaches the controller. The
override ratio is capped by the cell's safety.max_override_pct. Before motion the controller must be
in EXT mode with servo on and no alarm. While the arm moves, motion state and alarms are polled;
an alarm, a stop request, a timeout or a dead link aborts the motion and raises. Joints come from
the client's steady poller: a stale or missing reading raises, never returns zeros.

Trajectories go out as LinearSplinePoint commands (one per waypoint, with its segment time), so the
controller follows the planned path and timing, slowed only by the override (or, with
trajectory_command="ptp", as smoothed PTP points with per-segment speed ratios); `move_to` is a PTP
motion for technicians (`twin robot move/home`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from twin.config import CellConfig
from twin.errors import SafetyError, TwinError
from twin.real import hrss_protocol as hp
from twin.real.gripper import GripperSettings, XEG32Gripper
from twin.real.hrss_client import (
    AlarmError,
    ClientSettings,
    ControllerError,
    HRSSClient,
    HRSSError,
    NotReadyError,
)
from twin.safety import SafetyLimits

log = logging.getLogger(__name__)
FIRST_READING_S = 1.0  # how long connect waits for the poller's first joint reading


class MotionError(HRSSError):
    """A motion did not finish as commanded (aborted, timed out, or stopped short of its target)."""


@dataclass(frozen=True)
class HRSSRobotSettings:
    override_pct: int = 20  # requested override; must not exceed max_override_pct
    max_override_pct: float = 20.0  # the cell's cap (config safety.max_override_pct)
    ptp_speed_pct: int = 100
    ptp_acc_time_s: float = 0.3
    poll_hz: float = 200.0  # steady joint reading (twice the twin's 100 Hz mirroring: margin for jitter)
    joint_max_age_s: float = 0.25  # older than this: no measurement (StaleStateError)
    status_period_s: float = 0.02  # motion state while moving
    alarm_period_s: float = 0.1  # alarms while moving
    goal_tolerance_deg: float = 0.25
    start_tolerance_deg: float = 1.0  # a trajectory starting at times[0] = 0 must start here
    motion_timeout_factor: float = 1.5  # x the expected duration at the override, plus the margin
    motion_timeout_margin_s: float = 2.0
    max_spline_points: int = 900  # the controller's motion register holds 1000
    # "spline": one LinearSplinePoint per waypoint (timed; the default). "ptp": one smoothed
    # PtpJointWithVelocity per waypoint (what HIWIN's ROS 2 driver deploys), for a controller
    # that turns out not to take spline points (they have no caller in HIWIN's code).
    trajectory_command: str = "spline"
    ptp_stream_acc_time_s: float = 0.1
    client: ClientSettings = field(default_factory=ClientSettings)
    gripper: GripperSettings = field(default_factory=GripperSettings)


@dataclass(frozen=True)
class RobotStatus:
    version: str
    hrss_mode: int
    operation_mode: int
    servo_on: bool
    override_pct: int
    ptp_speed_pct: int
    motion_state: int
    alarms: list[hp.Alarm]
    joints_deg: list[float]
    tool_xyz_mm: list[float]  # the controller's own tool pose (compare with twin.kinematics FK)
    tool_abc_deg: list[float]

    @property
    def hrss_mode_name(self) -> str:
        return _enum_name(hp.HrssMode, self.hrss_mode)

    @property
    def motion_state_name(self) -> str:
        return _enum_name(hp.MotionState, self.motion_state)

    def as_dict(self) -> dict:
        return {
            "version": self.version,
            "hrss_mode": self.hrss_mode_name,
            "operation_mode": _enum_name(hp.OperationMode, self.operation_mode),
            "servo_on": self.servo_on,
            "override_pct": self.override_pct,
            "ptp_speed_pct": self.ptp_speed_pct,
            "motion_state": self.motion_state_name,
            "alarms": [a.text for a in self.alarms],
            "joints_deg": self.joints_deg,
            "tool0_controller": {"xyz_mm": self.tool_xyz_mm, "abc_deg": self.tool_abc_deg},
        }


def _enum_name(enum_type, value: int) -> str:
    try:
        return enum_type(value).name
    except ValueError:
        return f"unknown ({value})"


class HRSSRobot:
    """twin.interfaces.Robot on an HRSS controller. `connect()` first, `enable()` before motion."""

    def __init__(
        self,
        host: str,
        ports: Sequence[int] = hp.DEFAULT_PORTS,
        settings: HRSSRobotSettings | None = None,
        safety: SafetyLimits | None = None,
        on_joints: Callable[[np.ndarray, float], None] | None = None,
    ) -> None:
        if safety is None:
            raise SafetyError("HRSSRobot needs safety limits: motion without them is never sent")
        self.settings = settings or HRSSRobotSettings()
        if self.settings.trajectory_command not in ("spline", "ptp"):
            raise TwinError(
                f"trajectory_command {self.settings.trajectory_command!r}: expected 'spline' or 'ptp'"
            )
        if self.settings.override_pct > self.settings.max_override_pct:
            raise SafetyError(
                f"override {self.settings.override_pct} % exceeds the cell's cap "
                f"{self.settings.max_override_pct:g} % (safety.max_override_pct)"
            )
        self.safety = safety
        self.client = HRSSClient(host, ports, self.settings.client)
        self.gripper = XEG32Gripper(self.client, self.settings.gripper)
        self._on_joints = on_joints
        self._stop_requested = threading.Event()
        self._send_lock = threading.RLock()  # stop() may run in the sending thread (failure callbacks)
        self._override = self.settings.override_pct
        self.commanded: np.ndarray | None = None  # the last target sent (radians), the twin's ghost

    @classmethod
    def from_config(
        cls,
        host: str,
        config: CellConfig,
        ports: Sequence[int] = hp.DEFAULT_PORTS,
        override_pct: float | None = None,
        on_joints: Callable[[np.ndarray, float], None] | None = None,
        **settings: object,
    ) -> HRSSRobot:
        """Safety limits and the override cap from the cell config (override defaults to the cap)."""
        from twin.kinematics import Kinematics

        cap = float(config.safety.max_override_pct)
        override = cap if override_pct is None else override_pct
        if override != int(override) or override < 1:
            raise TwinError(f"override {override!r}: expected an integer percent in 1..{cap:g}")
        robot_settings = HRSSRobotSettings(override_pct=int(override), max_override_pct=cap, **settings)
        safety = SafetyLimits.from_config(config, Kinematics(config.robot.tcp_offset))
        return cls(host, ports, robot_settings, safety, on_joints)

    # --- connection and state ----------------------------------------------------------------------

    def connect(self) -> None:
        """Open the link, take permissions, start reading joints at the steady rate."""
        self.client.connect()
        self.client.get_permissions()
        version = self.client.robot_version()
        if "HRSS" not in version and "HRDLL" not in version:
            log.warning("controller version %r names neither HRSS nor HRDLL", version)

        def forward(q_deg: np.ndarray, stamp: float) -> None:
            if self._on_joints is not None:
                self._on_joints(np.radians(q_deg), stamp)

        self.client.start_joint_polling(self.settings.poll_hz, forward)
        # the first reading, so that joint_positions() works as soon as connect returns
        self.client.latest_joints(self.settings.joint_max_age_s, wait_s=FIRST_READING_S)

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> HRSSRobot:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def status(self) -> RobotStatus:
        c = self.client
        xyz_mm, abc_deg = c.tool_pose()
        return RobotStatus(
            version=c.robot_version(),
            hrss_mode=c.hrss_mode(),
            operation_mode=c.operation_mode(),
            servo_on=c.servo_on(),
            override_pct=c.override(),
            ptp_speed_pct=c.ptp_speed(),
            motion_state=c.motion_state(),
            alarms=c.alarms(),
            joints_deg=[round(float(v), 3) for v in c.joints_deg()],
            tool_xyz_mm=[round(float(v), 2) for v in xyz_mm],
            tool_abc_deg=[round(float(v), 3) for v in abc_deg],
        )

    def enable(self) -> None:
        """Auto mode, PTP speed, capped override, servo on; refuses unless EXT and alarm-free."""
        self._require_remote_and_no_alarm()
        c = self.client
        try:
            c.set_operation_mode(hp.OperationMode.AUTO)  # resets override to 10 %: set it after
        except ControllerError as error:
            fallback = c.assumptions.permissions_fallback_level
            refused = (hp.Result.NOT_ALLOWED_IN_MODE, hp.Result.NOT_ACCEPTED_IN_STATE)
            if error.result not in refused or fallback is None:
                raise
            log.warning(
                "operator rights refused at level %d; asking with level %d",
                c.assumptions.permissions_level,
                fallback,
            )
            c.get_permissions(fallback)
            c.set_operation_mode(hp.OperationMode.AUTO)
        c.set_ptp_speed(self.settings.ptp_speed_pct)
        c.set_override(self._override)
        if not c.servo_on():
            c.set_servo(True)
            time.sleep(c.assumptions.servo_on_settle_s)

    def set_override(self, percent: int) -> None:
        """Change the override ratio, never above the cell's cap."""
        if percent > self.settings.max_override_pct:
            raise SafetyError(
                f"override {percent} % exceeds the cell's cap {self.settings.max_override_pct:g} %"
            )
        self.client.set_override(percent)
        self._override = percent

    def _require_remote_and_no_alarm(self) -> None:
        mode = self.client.hrss_mode()
        if mode != hp.HrssMode.EXT:
            raise NotReadyError(
                f"controller is in HRSS mode {_enum_name(hp.HrssMode, mode)} ({mode}), not EXT (3): "
                "switch it to EXT on the teach pendant"
            )
        self._raise_on_alarms()

    def _raise_on_alarms(self) -> None:
        alarms = self.client.alarms()
        if alarms:
            raise AlarmError(f"controller alarm {', '.join(a.text for a in alarms)}: motion stopped", alarms)

    def _require_ready(self) -> None:
        self._require_remote_and_no_alarm()
        if not self.client.servo_on():
            raise NotReadyError("servo is off: call enable() (twin robot ... turns it on) before motion")
        if self.client.operation_mode() != hp.OperationMode.AUTO:
            raise NotReadyError("controller is in Manual operation mode: call enable() before motion")
        override = self.client.override()
        if override != self._override:  # changed on the pendant (or by another client)
            raise SafetyError(
                f"controller override is {override} %, not the {self._override} % this driver set "
                f"(cap {self.settings.max_override_pct:g} %): call enable() to set it again"
            )

    # --- the Robot interface -----------------------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        """The measured joints, no older than joint_max_age_s; waiting, if the newest is older, for
        the poll in flight while it is within the link's reply timeout."""
        wait = self.client.settings.reply_timeout_s
        return np.radians(self.client.latest_joints(self.settings.joint_max_age_s, wait_s=wait))

    def follow_trajectory(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Check the whole trajectory from the measured joints, then stream it as spline points."""
        times = np.asarray(times, dtype=float)
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        if positions.shape[1:] != (6,) or len(times) != len(positions) or len(times) == 0:
            raise SafetyError(
                f"trajectory must be K times and K x 6 joints; got {times.shape}, {positions.shape}"
            )
        q_now = self.joint_positions()
        if times[0] > 0:
            self.safety.check_joint_trajectory(times, positions, q_start=q_now)
            segment_times = np.diff(np.concatenate([[0.0], times]))
            points, previous = positions, np.vstack([q_now, positions[:-1]])
        else:
            offset = np.degrees(np.max(np.abs(positions[0] - q_now)))
            if offset > self.settings.start_tolerance_deg:
                raise SafetyError(
                    f"trajectory starts {offset:.2f} deg from the measured joints "
                    f"(tolerance {self.settings.start_tolerance_deg} deg)"
                )
            self.safety.check_joint_trajectory(times, positions)
            segment_times, points, previous = np.diff(times), positions[1:], positions[:-1]
        if len(points) > self.settings.max_spline_points:
            raise SafetyError(
                f"trajectory has {len(points)} points; at most {self.settings.max_spline_points} fit "
                "the controller's motion register"
            )
        if len(points) == 0:
            return
        if self.settings.trajectory_command == "ptp":
            send = self._ptp_stream_sender(previous, points, segment_times)
        else:
            send = self._spline_sender(segment_times)
        self._start_motion()
        try:
            for k, q in enumerate(points):
                with self._send_lock:  # stop() cannot slip between this check and the send
                    if self._stop_requested.is_set():
                        raise MotionError("motion stopped on request")
                    send(k, q)
            self.commanded = points[-1].copy()
            self._wait(points[-1], float(times[-1]))
        except BaseException:
            self._abort_quietly()
            raise

    def _spline_sender(self, segment_times: np.ndarray) -> Callable[[int, np.ndarray], None]:
        """Point k as a LinearSplinePoint with its segment time (or time from the stream start)."""
        stamps = segment_times
        if not self.client.assumptions.spline_time_is_segment:
            stamps = np.cumsum(segment_times)
        return lambda k, q: self.client.spline_point(np.degrees(q), float(stamps[k]))

    def _ptp_stream_sender(
        self, previous: np.ndarray, points: np.ndarray, segment_times: np.ndarray
    ) -> Callable[[int, np.ndarray], None]:
        """Point k as a smoothed PtpJointWithVelocity whose ratio makes the controller cover the
        segment in its planned time (the cell's max_joint_speed_deg_s taken as the controller's
        100 % speeds), as HIWIN's ROS 2 driver streams PTP points. A dwell (no motion) collapses."""
        fraction = np.max(
            np.abs(points - previous) / (segment_times[:, None] * self.safety.max_speed), axis=1
        )
        ratio = np.clip(100.0 * fraction / (self.settings.ptp_speed_pct / 100.0), 0.1, 100.0)
        acc_time = self.settings.ptp_stream_acc_time_s

        def send(k: int, q: np.ndarray) -> None:
            self.client.ptp_joint_with_velocity(np.degrees(q), float(ratio[k]), acc_time, smoothing=True)

        return send

    def move_to(self, q_target: np.ndarray, ratio_pct: float = 100.0) -> None:
        """PTP (joint-interpolated) move to q_target (rad) at `ratio_pct` of PTP speed x override."""
        q_target = np.asarray(q_target, dtype=float)
        q_now = self.joint_positions()
        if not 0 < ratio_pct <= 100:
            raise TwinError(f"PTP ratio {ratio_pct!r}: expected a percent in (0, 100]")
        scale = ratio_pct / 100 * self.settings.ptp_speed_pct / 100 * self._override / 100
        duration = float(np.max(np.abs(q_target - q_now) / (self.safety.max_speed * scale)))
        if duration <= 0:
            return
        # The controller moves no faster than the scaled rated speeds: check the path at that pace.
        self.safety.check_joint_trajectory(np.array([duration]), q_target[None, :], q_start=q_now)
        self._start_motion()
        try:
            with self._send_lock:
                if self._stop_requested.is_set():
                    raise MotionError("motion stopped on request")
                self.client.ptp_joint_with_velocity(
                    np.degrees(q_target), ratio_pct, self.settings.ptp_acc_time_s
                )
            self.commanded = q_target.copy()
            ramps = self.settings.ptp_acc_time_s * 100 / self._override  # accelerate + brake
            self._wait(q_target, (duration + ramps) * self._override / 100)
        except BaseException:
            self._abort_quietly()
            raise

    def stop(self) -> None:
        """Abort motion now, from any other thread (in the moving thread, Ctrl-C's
        KeyboardInterrupt does the same); a dead link has already stopped the arm."""
        self._stop_requested.set()
        with self._send_lock:
            self._abort_quietly()

    def gripper_open(self) -> None:
        self._require_ready()
        self.gripper.open()

    def gripper_close(self, force: float = 1.0) -> float:
        self._require_ready()
        return self.gripper.close(force)

    def gripper_width(self) -> float:
        return self.gripper.width()

    # --- helpers -----------------------------------------------------------------------------------

    def _start_motion(self) -> None:
        self._stop_requested.clear()
        self._require_ready()

    def _abort_quietly(self) -> None:
        if self.client.alive:
            try:
                self.client.abort()
            except HRSSError as error:
                log.error("MotionAbort failed: %s", error)

    def _wait(self, target: np.ndarray, planned_s: float) -> None:
        """Until the controller is idle at the target; raises on alarm, stop, timeout or link loss."""
        expected = planned_s * 100.0 / self._override
        limit = expected * self.settings.motion_timeout_factor + self.settings.motion_timeout_margin_s
        deadline = time.monotonic() + limit
        tolerance = np.radians(self.settings.goal_tolerance_deg)
        idle_away_since: float | None = None
        next_alarm_check = 0.0
        while True:
            if self._stop_requested.is_set():
                raise MotionError("motion stopped on request")
            state = self.client.motion_state()
            if time.monotonic() >= next_alarm_check:
                self._raise_on_alarms()
                next_alarm_check = time.monotonic() + self.settings.alarm_period_s
            error = float(np.max(np.abs(self.joint_positions() - target)))
            if state in self.client.assumptions.idle_states:
                if error <= tolerance:
                    return
                idle_away_since = idle_away_since or time.monotonic()
                if time.monotonic() - idle_away_since > 0.3:
                    self._raise_on_alarms()
                    raise MotionError(
                        f"controller reports idle {np.degrees(error):.2f} deg from the target "
                        "(motion aborted on the controller?)"
                    )
            elif state == hp.MotionState.SERVER_OFF:
                self._raise_on_alarms()  # an alarm switches the servo off: report the alarm
                raise MotionError("servo went off during motion")
            else:
                idle_away_since = None
            if time.monotonic() > deadline:
                raise MotionError(
                    f"motion did not finish within {limit:.1f} s "
                    f"(still {np.degrees(error):.2f} deg from the target); aborted"
                )
            time.sleep(self.settings.status_period_s)
