"""`twin run --mode real`: the sim loop on the HIWIN cell (or its emulator), behind guards.

Only what sits behind the Robot and Camera interfaces differs from sim, plus what real hardware needs:
- the camera is a RealSense, a recording, or the emulator's stream; the calibration file corrects its
  frames (intrinsics, depth scale) and gives the camera pose the heightmaps are built with;
- every plan runs in the twin preview first (twin.real.preview), against the observed heightmap;
- the twin mirror follows the measured joints (>= 100 Hz) and is the watchdog: a silent link, or an
  arm that diverges from its command, aborts the motion and ends the run;
- the first motion needs confirmation (or --yes); --dry-run sends no motion at all;
- Ctrl-C, a viewer's stop, an alarm, a camera that stops or freezes: motion is aborted and the run
  ends with the reason and a non-zero exit.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from twin.errors import ConfigError, RuntimeFault, TwinError
from twin.interfaces import Camera, Sink, SinkStarter
from twin.real.hrss_protocol import DEFAULT_PORTS
from twin.types import RGBDFrame

if TYPE_CHECKING:
    from twin.runtime import RunSettings


class RunStopped(RuntimeFault):
    """The run was stopped by a guard; the message is the guard's reason."""


def open_camera(spec: str, robot_host: str | None) -> Camera:
    """realsense | realsense:SERIAL | bag:FILE | emulator | emulator:PORT (on the robot's host)."""
    kind, _, detail = spec.partition(":")
    if kind == "realsense":
        from twin.real.realsense import RealSenseCamera

        return RealSenseCamera(serial=detail or None)
    if kind == "bag" and detail:
        from twin.real.realsense import RecordingCamera

        return RecordingCamera(detail)
    if kind == "emulator":
        from twin.real.emulator_camera import DEFAULT_CAMERA_PORT, EmulatorCamera

        if detail and not detail.isdigit():
            raise ConfigError(f"--camera {spec!r}: expected emulator:PORT with a port number")
        return EmulatorCamera(robot_host or "127.0.0.1", int(detail) if detail else DEFAULT_CAMERA_PORT)
    raise ConfigError(f"--camera {spec!r}: expected realsense[:SERIAL], bag:FILE or emulator[:PORT]")


class CalibratedCamera:
    """A camera whose frames carry the calibration's intrinsics and depth scale."""

    def __init__(self, camera: Camera, calibration) -> None:
        self._camera, self._calibration = camera, calibration
        self._checked = False

    def read(self) -> RGBDFrame:
        frame = self._camera.read()
        if not self._checked:
            self._calibration.check_matches(frame.intrinsics, serial=getattr(self._camera, "serial", None))
            self._checked = True
        return dataclasses.replace(frame, depth=frame.depth * np.float32(self._calibration.depth_scale),
                                   intrinsics=self._calibration.intrinsics)

    def close(self) -> None:
        close = getattr(self._camera, "close", None)
        if close is not None:
            close()


class StopSignal:
    """The first reason any guard gives for stopping; tripping it aborts the arm and the loop."""

    def __init__(self, on_trip) -> None:
        self._on_trip, self.reason, self._lock = on_trip, "", threading.Lock()

    def trip(self, reason: str) -> None:
        with self._lock:
            if self.reason:
                return
            self.reason = reason
        self._on_trip(reason)

    def raise_if_tripped(self) -> None:
        if self.reason:
            raise RunStopped(self.reason)


def guard_stop(control, stop_arm) -> StopSignal:
    """The run's stop signal: tripping it aborts the arm's motion and ends the loop; the viewer's
    Stop button (RunControl.request_stop) trips it too, so it aborts a motion in flight."""

    def abort(reason: str) -> None:
        print(f"twin run: stopping: {reason}", flush=True)
        stop_arm()
        control.request_stop()

    stop = StopSignal(abort)
    control.on_stop(lambda: stop.trip("stopped from the viewer"))
    return stop


class GuardedRobot:
    """The real arm behind the run's guards: nothing moves after a stop, the first motion is
    confirmed, and a dry run checks every command without sending it."""

    def __init__(self, robot, stop: StopSignal, assume_yes: bool, dry_run: bool) -> None:
        self._robot, self._stop, self._assume_yes, self.dry_run = robot, stop, assume_yes, dry_run
        self._confirmed = False
        self.dry_run_commands: list[str] = []
        self._trajectory: np.ndarray | None = None  # the path in progress, densely sampled

    @property
    def commanded(self) -> np.ndarray | None:
        """The target of the motion in progress, else the last one sent (the viewer's ghost)."""
        trajectory = self._trajectory
        return trajectory[-1].copy() if trajectory is not None else self._robot.commanded

    def deviation(self, q: np.ndarray) -> float:
        """How far (rad, worst joint) the measured joints are from the commanded path: the nearest
        point of the trajectory in progress, or the last target once it ended. Path, not timing:
        the controller may run behind the stream of points (the driver times the motion out)."""
        trajectory = self._trajectory
        if trajectory is None:
            target = self._robot.commanded
            return 0.0 if target is None else float(np.max(np.abs(q - target)))
        nearest = trajectory[int(np.argmin(np.sum((trajectory - q) ** 2, axis=1)))]
        return float(np.max(np.abs(q - nearest)))

    def _before_motion(self, what: str) -> bool:
        """True when the motion may be sent; raises when the run is stopped or the operator says no."""
        self._stop.raise_if_tripped()
        if self.dry_run:
            self.dry_run_commands.append(what)
            print(f"dry run: would send {what}", flush=True)
            return False
        if not self._confirmed:
            from twin.real.confirm import confirm_motion

            override = self._robot.settings.override_pct
            confirm_motion(f"First motion of the real arm ({what}) at {override} % speed: go?",
                           self._assume_yes)
            self._confirmed = True
        return True

    def joint_positions(self) -> np.ndarray:
        return self._robot.joint_positions()

    def follow_trajectory(self, times: np.ndarray, positions: np.ndarray) -> None:
        times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
        what = f"a trajectory of {len(times)} points over {times[-1]:.2f} s"
        if self._before_motion(what):
            if times[0] > 0:  # the arm starts where it is
                times = np.concatenate([[0.0], times])
                positions = np.vstack([self._robot.joint_positions(), positions])
            self._trajectory = self._densify(positions)
            try:
                self._robot.follow_trajectory(times, positions)  # checks the safety limits itself
            finally:
                self._trajectory = None
        else:  # a dry run still proves every command would pass the limits
            q_start = self._robot.joint_positions() if times[0] > 0 else None
            self._robot.safety.check_joint_trajectory(times, positions, q_start=q_start)
        self._stop.raise_if_tripped()

    @staticmethod
    def _densify(q: np.ndarray, max_step: float = np.radians(0.5)) -> np.ndarray:
        steps = [q[:1]]
        for a, b in zip(q[:-1], q[1:], strict=True):
            count = max(1, int(np.ceil(np.max(np.abs(b - a)) / max_step)))
            steps.append(a + (b - a) * (np.arange(1, count + 1)[:, None] / count))
        return np.vstack(steps)

    def stop(self) -> None:
        self._robot.stop()

    def gripper_open(self) -> None:
        if self._before_motion("gripper open"):
            self._robot.gripper_open()

    def gripper_close(self, force: float = 1.0) -> float:
        if self._before_motion(f"gripper close (force {force:.2f})"):
            return self._robot.gripper_close(force)
        return 0.001  # a dry run grasps nothing: the jaws would close fully

    def gripper_width(self) -> float:
        return 0.001 if self.dry_run else self._robot.gripper_width()


@dataclass(frozen=True)
class RealSettings:
    """What `twin run --mode real` needs beyond twin.runtime.RunSettings (the commands layer fills
    it from the flags)."""

    robot: str  # the HRSS controller's address
    calibration: str  # the camera-to-base calibration file (twin calibrate writes one)
    ports: tuple[int, int, int] = DEFAULT_PORTS  # command, event, file
    camera: str = "realsense"  # see open_camera
    train: bool = False  # keep training online
    out: str | None = None  # run folder for train (None: runs/real-<time>)
    dry_run: bool = False  # everything except sending motion
    max_speed: float | None = None  # override ratio cap in percent (None: the cell's)
    assume_yes: bool = False  # do not ask before the first motion


def run_real(settings: RunSettings, real: RealSettings, sinks: SinkStarter | None = None) -> dict:
    """Build the real cell, run the episodes, stop the arm whatever happens; returns the summary."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from calibration.calib_file import load_calibration
    from twin.config import load_cell_config
    from twin.env import CellEnv
    from twin.events import EventBus
    from twin.policies import make_policy
    from twin.real.hrss_robot import HRSSRobot
    from twin.real.mirror import TwinMirror
    from twin.real.preview import TwinPreview
    from twin.runtime import RunControl, Runner, print_progress, run_summary

    host = real.robot
    calibration = load_calibration(real.calibration)
    config = load_cell_config(settings.cell)
    if settings.episodes < 1:
        raise ConfigError(f"--episodes {settings.episodes}: expected at least 1")
    bus, control = EventBus(), RunControl()
    preview = TwinPreview(config)
    twin_world = preview.world  # the mirror writes the measured joints here; viewers draw it
    # the driver feeds the mirror (bound below, before connect() starts the joint poller)
    robot = HRSSRobot.from_config(host, config, real.ports, override_pct=real.max_speed,
                                  on_joints=lambda q, measured_at: mirror.push(q, measured_at))
    stop = guard_stop(control, robot.stop)
    guarded = GuardedRobot(robot, stop, assume_yes=real.assume_yes, dry_run=real.dry_run)
    mirror = TwinMirror(twin_world.model, twin_world.data, twin_world.arm_qpos_adr, on_fault=stop.trip,
                        commanded=lambda: guarded.commanded, deviation=guarded.deviation, bus=bus,
                        stale_after_s=config.safety.watchdog_s)
    camera = CalibratedCamera(open_camera(real.camera, host), calibration)

    def run_preview(plan, heightmaps) -> None:
        preview.update_scene(heightmaps)
        preview.check(plan)

    started_sinks: list[Sink] = []
    started = time.perf_counter()
    try:
        # Everything slow comes before connect() starts the joint poller and the watchdog: importing
        # torch alone holds the GIL for 250-510 ms (more under load), starving the poller.
        kinematics = robot.safety.kinematics
        env = CellEnv(guarded, camera, config, kinematics, world=None, camera_pose=calibration.camera_pose,
                      preview=run_preview)
        options = {"checkpoint": settings.checkpoint} if settings.checkpoint else {}
        if settings.policy == "learned":
            import torch

            torch.set_num_threads(1)  # leave a core to the driver's joint poller and the mirror
        policy = make_policy(settings.policy, **options)
        if sinks is not None:
            started_sinks = sinks.start(bus, control, twin_world)
        online = None
        if real.train:
            from twin.real.online_training import OnlineTraining

            run_dir = Path(real.out) if real.out else Path("runs") / time.strftime("real-%Y%m%d-%H%M%S")
            online = OnlineTraining(policy, run_dir, config.workspace.bounds)
            print(f"training online: checkpoints and transitions in {run_dir}", flush=True)
        runner = Runner(env, policy, bus, control, progress=print_progress, learner=online)

        # Start-up's ~240k objects (torch, MuJoCo, the policy) live as long as the run: a full
        # garbage collection over them stalls every thread, the joint poller included, for ~50-100 ms
        # on 2 cores (more in a bigger process), a good part of the 0.25 s the driver allows a joint
        # reading to age. Frozen, they are never scanned again.
        gc.freeze()
        robot.connect()
        robot.client.on_failure(stop.trip)
        mirror.start()
        if not real.dry_run:
            robot.enable()
        trials = runner.run(None, settings.episodes, settings.seed)
        stop.raise_if_tripped()
    except KeyboardInterrupt:
        stop.trip("interrupted (Ctrl-C)")
        raise
    except TwinError as error:
        stop.trip(str(error))
        raise RunStopped(stop.reason) from None
    finally:
        mirror.stop()
        for sink in started_sinks:
            sink.close()
        camera.close()
        robot.close()
    stats = mirror.stats()
    return run_summary(trials, started, "real", settings, "real", dry_run=real.dry_run,
                       mirror_rate_hz=stats.rate_hz, mirror_lag_p99_ms=stats.lag_p99_ms,
                       tracking_error_deg=stats.tracking_error_deg)
