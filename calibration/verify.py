"""Checking a calibration: touch tests, and what an error costs heightmaps.

The board touch test puts the board at fresh poses (not used in the solve) and compares, for every
corner the camera sees, where the camera says it is (its pixel and measured depth, back-projected
with the calibrated pose and depth scale - the path every heightmap takes) with where the arm says
it is (kinematics and the solved board mount). It needs no ground truth, so it runs on the real cell.

The marker touch test finds an ArUco marker lying on the table in the camera image, turns its
centre into a Base point the same way, and drives the tool tip (pointing down) to hover just above
it: on the real cell the operator sees the gap; in the twin it is measured against the truth. It
checks the whole chain the policy uses, tool offset included.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import cv2
import numpy as np

from calibration.analysis import Sample
from calibration.board import TableMarker
from calibration.calib_file import Calibration
from calibration.pose_plan import PosePlanParams, plan_poses
from calibration.routine import corner_depths, move_through, visit_and_sample
from calibration.stillness import Clock, wait_until_still
from calibration.twin_check import TwinCheck
from twin.config import CellConfig
from twin.errors import TwinError
from twin.interfaces import Camera, Robot
from twin.motion import MotionPlanner, tool_down_pose
from twin.safety import SafetyLimits
from twin.types import CameraIntrinsics, Workspace

VERIFY_POSES = 6
HOVER = 0.010  # the tool tip stops this far above the marker
APPROACH = 0.08  # and comes down to it from this far above


class MarkerNotFoundError(TwinError):
    """The touch test's marker is not in the camera image."""


def marker_centre_pixel(image: np.ndarray, marker: TableMarker) -> np.ndarray:
    """The marker centre in the image (2,): the crossing of its diagonals (perspective-correct)."""
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, parameters).detectMarkers(grey)
    found = [] if ids is None else [int(i) for i in np.asarray(ids).ravel()]
    if marker.marker_id not in found:
        raise MarkerNotFoundError(
            f"touch-test marker {marker.dictionary} id {marker.marker_id} not in the image "
            f"(markers seen: {found})"
        )
    a, b, c, d = np.asarray(corners[found.index(marker.marker_id)], dtype=float).reshape(4, 2)
    # a + t (c - a) = b + s (d - b): the diagonals a-c and b-d cross at the centre's image
    t, _ = np.linalg.solve(np.c_[c - a, b - d], b - a)
    return a + t * (c - a)


def locate_marker(
    image: np.ndarray, depth: np.ndarray, calibration: Calibration, marker: TableMarker
) -> np.ndarray:
    """The marker centre in the Base frame, from its pixel and the measured depth there."""
    pixel = marker_centre_pixel(image, marker)
    depth_at = corner_depths(depth, pixel[None, :], half=3)[0]
    if not np.isfinite(depth_at):
        raise MarkerNotFoundError("touch-test marker: the camera measured no depth at its centre")
    point = back_project(
        pixel[None, :], np.array([depth_at * calibration.depth_scale]), calibration.intrinsics
    )[0]
    return calibration.camera_pose[:3, :3] @ point + calibration.camera_pose[:3, 3]


def touch_marker(
    robot: Robot,
    camera: Camera,
    kinematics,
    config: CellConfig,
    calibration: Calibration,
    clock: Clock,
    marker: TableMarker,
    on_hover: Callable[[], None] | None = None,
) -> dict:
    """Find the marker (the arm must be out of view), hover the tool tip HOVER above it, come back.
    Returns the target and where the arm's kinematics puts the tool tip while hovering; `on_hover`
    runs while it hovers (the twin measures the true gap there; the real cell could pause)."""
    frame = camera.read()
    target = locate_marker(frame.rgb, frame.depth, calibration, marker)
    limits = SafetyLimits.from_config(config, kinematics)
    planner = MotionPlanner(kinematics, limits, config)
    start = robot.joint_positions()
    above = kinematics.ik(
        tool_down_pose(target[0], target[1], target[2] + APPROACH, 0.0),
        frame="tcp",
        q_current=np.radians(np.asarray(config.robot.home_deg, dtype=float)),
    )
    hover = kinematics.ik(
        tool_down_pose(target[0], target[1], target[2] + HOVER, 0.0), frame="tcp", q_current=above
    )
    try:
        move_through(robot, planner, [above, hover], "touch test")
        joints = wait_until_still(robot, clock)
        tool_tip = kinematics.fk(joints, frame="tcp")[:3, 3]
        if on_hover is not None:
            on_hover()
        move_through(robot, planner, [above, start], "back from the touch test")
    except BaseException:
        robot.stop()
        raise
    return {"marker_target": target.tolist(), "tool_tip": tool_tip.tolist(), "hover_m": HOVER}


def back_project(pixels: np.ndarray, depths: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Camera-frame points (N, 3) from pixels (N, 2) and depths along the optical axis (N,)."""
    x = (pixels[:, 0] - intrinsics.cx) / intrinsics.fx
    y = (pixels[:, 1] - intrinsics.cy) / intrinsics.fy
    return np.c_[x, y, np.ones(len(pixels))] * depths[:, None]


def touch_errors(samples: list[Sample], calibration: Calibration) -> dict[str, float]:
    """3D corner errors (mm) between the camera's and the arm's account of each corner, by PnP
    (pose of the whole board) and by depth (each corner's own pixel + depth)."""
    pose = calibration.camera_pose
    by_pnp, by_depth = [], []
    for s in samples:
        via_arm = s.view.object_points @ (s.base_from_flange @ calibration.flange_from_board)[:3, :3].T
        via_arm += (s.base_from_flange @ calibration.flange_from_board)[:3, 3]
        via_pnp = (pose @ s.view.cam_from_board)[:3, :3] @ s.view.object_points.T
        via_pnp = via_pnp.T + (pose @ s.view.cam_from_board)[:3, 3]
        by_pnp.append(np.linalg.norm(via_pnp - via_arm, axis=1))
        valid = np.isfinite(s.corner_depths) & (s.corner_depths > 0)
        camera_points = back_project(
            s.view.image_points[valid],
            s.corner_depths[valid] * calibration.depth_scale,
            calibration.intrinsics,
        )
        via_depth = camera_points @ pose[:3, :3].T + pose[:3, 3]
        by_depth.append(np.linalg.norm(via_depth - via_arm[valid], axis=1))
    pnp, depth = np.concatenate(by_pnp) * 1000.0, np.concatenate(by_depth) * 1000.0
    if depth.size == 0:
        raise TwinError("touch test: the camera measured no depth at any board corner")
    return {
        "touch_pnp_median_mm": float(np.median(pnp)),
        "touch_pnp_max_mm": float(np.max(pnp)),
        "touch_depth_median_mm": float(np.median(depth)),
        "touch_depth_max_mm": float(np.max(depth)),
        "touch_corners": int(pnp.size),
    }


def heightmap_shift(
    estimated_pose: np.ndarray, true_pose: np.ndarray, workspace: Workspace, size: int, height: float = 0.06
) -> tuple[float, float]:
    """(largest shift in heightmap pixels, largest height error in mm) of points the camera sees in
    the workspace box (table to `height` above it) when heightmaps use `estimated_pose` instead of
    the truth: a point seen at camera coordinates c lands at estimated_pose @ c."""
    xs = np.linspace(workspace.x_min, workspace.x_max, 16)
    ys = np.linspace(workspace.y_min, workspace.y_max, 16)
    zs = workspace.table_z + np.linspace(0.0, height, 4)
    points = np.array(np.meshgrid(xs, ys, zs)).reshape(3, -1).T
    moved = points @ (estimated_pose @ np.linalg.inv(true_pose))[:3, :3].T
    moved += (estimated_pose @ np.linalg.inv(true_pose))[:3, 3]
    pixel = (workspace.x_max - workspace.x_min) / size
    shift = np.linalg.norm((moved - points)[:, :2], axis=1) / pixel
    return float(shift.max()), float(np.abs(moved - points)[:, 2].max() * 1000.0)


def run_touch_test(
    robot: Robot,
    camera: Camera,
    kinematics,
    config: CellConfig,
    calibration: Calibration,
    clock: Clock,
    seed: int,
    count: int = VERIFY_POSES,
    progress: Callable[[str], None] | None = None,
) -> dict[str, float]:
    """Visit `count` fresh board poses aimed with the calibrated camera pose; report the touch errors."""
    limits = SafetyLimits.from_config(config, kinematics)
    planner = MotionPlanner(kinematics, limits, config)
    board = calibration.board
    twin = TwinCheck(config, board, calibration.flange_from_board)
    twin.camera_pose = calibration.camera_pose
    start = robot.joint_positions()
    plan = plan_poses(
        kinematics,
        calibration.camera_pose,
        calibration.intrinsics,
        board,
        start,
        limits.check_configuration,
        planner.plan_joint_move,
        limits.max_speed,
        seed,
        dataclasses.replace(PosePlanParams(), count=count),
        board_mount=calibration.flange_from_board,
        twin=twin,
        via_candidates=(np.radians(np.asarray(config.robot.home_deg, dtype=float)),),
    )
    try:
        samples, skipped = visit_and_sample(
            robot,
            camera,
            kinematics,
            planner,
            plan.poses,
            board,
            calibration.intrinsics,
            clock,
            progress=progress,
        )
        move_through(robot, planner, [*plan.return_via, start], "back to the start")
    except BaseException:
        robot.stop()
        raise
    if not samples:
        raise TwinError("touch test: the board was found in none of the poses: " + "; ".join(skipped[:3]))
    return {**touch_errors(samples, calibration), "touch_views": len(samples), "touch_skipped": len(skipped)}
