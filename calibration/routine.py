"""The calibration routine on any cell: plan poses, visit each, wait until still, detect, solve.

It drives only twin.interfaces.Robot and Camera (so the twin and the real arm run the same code);
every move is a twin.motion joint move, checked by twin.safety before it is sent.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibration.analysis import Analysis, Sample, analyse
from calibration.board import BoardSpec
from calibration.detect import MAX_REPROJECTION_PX, BoardNotFoundError, detect_board
from calibration.pose_plan import PlannedPose, PosePlanParams, nominal_board_mount, plan_poses
from calibration.solve import MIN_POSES, HandEyeSolution, refine_by_reprojection, solve_hand_eye
from calibration.stillness import Clock, StillnessDetector, wait_until_still
from calibration.twin_check import TwinCheck
from twin.config import CellConfig
from twin.errors import TwinError
from twin.interfaces import Camera, Robot
from twin.motion import MotionPlanner
from twin.safety import SafetyLimits
from twin.types import CameraIntrinsics

MIN_VIEWS = 8
FIRST_ROUND = 8  # views aimed with the configured camera pose before re-aiming with a solved one
DEPTH_PATCH = 2  # half-size of the window around a corner whose valid depths give its median depth


@dataclass
class RoutineResult:
    samples: list[Sample]
    skipped: list[str]  # one reason per pose that gave no usable view
    analysis: Analysis
    poses: list[PlannedPose]


def corner_depths(depth: np.ndarray, image_points: np.ndarray, half: int = DEPTH_PATCH) -> np.ndarray:
    """The median valid depth in a small window around each corner (NaN where none is valid)."""
    out = np.full(len(image_points), np.nan)
    for i, (u, v) in enumerate(np.rint(image_points).astype(int)):
        patch = depth[max(v - half, 0) : v + half + 1, max(u - half, 0) : u + half + 1]
        valid = patch[patch > 0]
        if valid.size:
            out[i] = float(np.median(valid))
    return out


def move_through(robot: Robot, planner: MotionPlanner, targets: list[np.ndarray], name: str) -> None:
    """Safety-checked joint moves through each target in turn."""
    for target in targets:
        for segment in planner.plan_joint_move(robot.joint_positions(), target, name=name).segments:
            robot.follow_trajectory(segment.times, segment.q)


def visit_and_sample(
    robot: Robot,
    camera: Camera,
    kinematics,
    planner: MotionPlanner,
    poses: list[PlannedPose],
    board: BoardSpec,
    intrinsics: CameraIntrinsics,
    clock: Clock,
    detector: StillnessDetector | None = None,
    progress: Callable[[str], None] | None = None,
    first_index: int = 0,
    max_reprojection_px: float = MAX_REPROJECTION_PX,
) -> tuple[list[Sample], list[str]]:
    """Move to each pose (safety-checked joint moves), wait until still, read the camera, detect."""
    samples, skipped = [], []
    for index, pose in enumerate(poses, start=first_index):
        move_through(robot, planner, [*pose.via, pose.joints], f"calibration pose {index}")
        joints = wait_until_still(robot, clock, detector)
        frame = camera.read()
        try:
            view = detect_board(frame.rgb, board, intrinsics, max_reprojection_px=max_reprojection_px)
        except BoardNotFoundError as error:
            skipped.append(f"pose {index}: {error}")
            if progress:
                progress(f"pose {index + 1}: skipped ({error})")
            continue
        samples.append(
            Sample(
                index,
                joints,
                kinematics.fk(joints, frame="flange"),
                view,
                corner_depths(frame.depth, view.image_points),
            )
        )
        if progress:
            progress(f"pose {index + 1}: {len(view.ids)} corners, {view.reprojection_px:.2f} px")
    return samples, skipped


def rough_solution(samples: list[Sample], intrinsics: CameraIntrinsics) -> HandEyeSolution:
    """A quick camera pose and board mount from the views so far (Shah, refined), to aim the
    remaining poses."""
    arm = [s.base_from_flange for s in samples]
    rough = solve_hand_eye(arm, [s.view.cam_from_board for s in samples], "shah")
    refined = refine_by_reprojection(
        rough,
        arm,
        [s.view.object_points for s in samples],
        [s.view.image_points for s in samples],
        intrinsics.matrix,
    )
    return refined


def run_routine(
    robot: Robot,
    camera: Camera,
    kinematics,
    config: CellConfig,
    board: BoardSpec,
    clock: Clock,
    seed: int,
    plan_params: PosePlanParams | None = None,
    intrinsics: CameraIntrinsics | None = None,
    progress: Callable[[str], None] | None = None,
) -> RoutineResult:
    """The whole routine, in two rounds. The first aims the board with the configured camera pose,
    which may be centimetres off, and the nominal board mount; the second re-aims with the camera
    pose and mount solved from the first round's views, so boards stay in view and unhidden however
    rough the config was. On any error the arm is stopped where it is; after the last view it
    returns to where it started."""
    limits = SafetyLimits.from_config(config, kinematics)
    planner = MotionPlanner(kinematics, limits, config)
    intrinsics = intrinsics or config.camera.intrinsics
    params = plan_params or PosePlanParams()
    start = robot.joint_positions()
    mount = nominal_board_mount(board)
    twin = TwinCheck(config, board, mount)
    first_count = min(FIRST_ROUND, params.count)
    rounds = [(first_count, config.camera.pose), (params.count - first_count, None)]
    samples: list[Sample] = []
    skipped: list[str] = []
    poses: list[PlannedPose] = []
    try:
        for number, (count, camera_guess) in enumerate(rounds):
            if count == 0:
                continue
            if camera_guess is None:  # re-aim with what the first round measured
                rough = rough_solution(samples, intrinsics)
                camera_guess, mount = rough.fixed, rough.mounted
                twin = TwinCheck(config, board, mount)
            twin.camera_pose = camera_guess
            last_round = number == len(rounds) - 1 or rounds[-1][0] == 0
            plan = plan_poses(
                kinematics,
                camera_guess,
                intrinsics,
                board,
                robot.joint_positions(),
                limits.check_configuration,
                planner.plan_joint_move,
                limits.max_speed,
                seed + number,
                dataclasses.replace(params, count=count),
                board_mount=mount,
                twin=twin,
                q_end=start if last_round else None,
                via_candidates=(np.radians(np.asarray(config.robot.home_deg, dtype=float)),),
            )
            got, missed = visit_and_sample(
                robot,
                camera,
                kinematics,
                planner,
                plan.poses,
                board,
                intrinsics,
                clock,
                progress=progress,
                first_index=len(poses),
            )
            samples += got
            skipped += missed
            poses += plan.poses
            if len(samples) < MIN_POSES:
                break  # the board is not seen: more poses would not help
        move_through(robot, planner, [*plan.return_via, start], "back to the start")
    except BaseException:
        robot.stop()
        raise
    if len(samples) < MIN_VIEWS:
        raise TwinError(
            f"only {len(samples)} of {len(poses)} poses gave a usable board view (need {MIN_VIEWS}); "
            f"first failure: {skipped[0] if skipped else 'none'}"
        )
    return RoutineResult(samples, skipped, analyse(samples, intrinsics), poses)
