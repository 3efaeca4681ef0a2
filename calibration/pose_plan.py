"""Calibration poses: the board in the camera's view at a spread of rotations, reachable and safe.

The board is mounted on a plate on the side of the XEG-32 body (see `nominal_board_mount`): with the
approach axis roughly horizontal along Base +y and the flange's z axis up, the board faces a
downward-looking camera square-on. Each pose tilts the board by up to `spread_deg` about its own x
and y axes and turns it by up to `spread_deg` in its plane (rotation spread matters more than the
number of poses; square-on views are avoided because their pose is ambiguous), at a random point
under the camera.
A candidate is kept only when IK reaches it, the safety limits accept the configuration, every
board corner projects inside the image with a margin (for a camera pose only known roughly), and the
MuJoCo twin (calibration.twin_check) sees every corner unhidden and no collision. Poses are then
ordered greedily by joint-space travel time so the arm's path stays short, and every leg of the
tour is a safety-checked joint move (through a via pose where the direct move is not).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from calibration.board import BoardSpec
from calibration.transforms import invert, make_pose
from twin.errors import SafetyError, TwinError, UnreachableError
from twin.types import CameraIntrinsics

if TYPE_CHECKING:
    from calibration.twin_check import TwinCheck

# The plate sits on standoffs above the XEG-32 body's +z side (body z +-16.5 mm), the middle of its
# printed face 40 mm above the flange axis, so the wedged plate's low end clears the body.
BOARD_FACE_Z = 0.040
BOARD_CENTRE_ON_FLANGE = (0.005, 0.060)  # flange x, y (m): over the middle of the gripper body
# The plate sits on a wedge: its face is turned this far from flange +z towards the flange (-y).
# Square-on to a downward camera, a flat plate needs the wrist (J5) bent ~105 deg, 10 deg from its
# limit, which blocks tilts one way; with the wedge every tilt of +-20..30 deg stays reachable.
BOARD_WEDGE_DEG = 20.0
MIN_TILT_DEG = 8.0  # |tilt| below this about both axes is too close to square-on


def nominal_board_mount(spec: BoardSpec) -> np.ndarray:
    """flange <- board for a board plate on the gripper body's +z side, printed side out.

    Without the wedge: board x = flange x, board y = -flange y, board z = -flange z (OpenCV's board z
    points into the board, so the printed face looks along flange +z); the wedge then turns the
    board about its x axis by BOARD_WEDGE_DEG. Nominal only: the solve estimates the real mount,
    so a plate glued a few millimetres or a degree off costs nothing.
    """
    wedge = Rotation.from_euler("x", BOARD_WEDGE_DEG, degrees=True).as_matrix()
    rotation = np.diag([1.0, -1.0, -1.0]) @ wedge
    centre = np.array([*BOARD_CENTRE_ON_FLANGE, BOARD_FACE_Z])
    return make_pose(rotation, centre - rotation @ spec.centre)


def board_outline(spec: BoardSpec) -> np.ndarray:
    """The four outer corners of the chequered area (4, 3) in the board frame."""
    width, height = spec.size
    return np.array([[0, 0, 0], [width, 0, 0], [width, height, 0], [0, height, 0]], dtype=float)


@dataclass(frozen=True)
class PosePlanParams:
    count: int = 25
    spread_deg: float = 30.0
    distance_range: tuple[float, float] = (0.36, 0.48)  # camera to board centre along the view (m)
    # Board centre offsets from the camera's axis in Base x and y (m). Biased away from the robot
    # (+y): nearer the base the folded arm raises its elbow between the camera and the board.
    offset_x: tuple[float, float] = (-0.08, 0.08)
    offset_y: tuple[float, float] = (-0.02, 0.09)
    image_margin_px: float = 50.0  # a few cm of camera pose error must not push the board out
    max_view_angle_deg: float = 55.0  # board normal to camera ray
    max_candidates: int = 4000


@dataclass
class PlannedPose:
    joints: np.ndarray
    base_from_board: np.ndarray  # where the board should be, with the nominal mount
    tilt_deg: np.ndarray  # about board x, board y, and in-plane
    via: list[np.ndarray] = field(default_factory=list)  # joint waypoints to pass on the way here


@dataclass
class PosePlan:
    """The tour: poses in visiting order (each with its via points) and the way back to the start."""

    poses: list[PlannedPose]
    return_via: list[np.ndarray]


def project(points: np.ndarray, cam_from_points: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    p = points @ cam_from_points[:3, :3].T + cam_from_points[:3, 3]
    uv = p @ intrinsics.matrix.T
    return np.where(p[:, 2:] > 0, uv[:, :2] / np.maximum(uv[:, 2:], 1e-9), np.nan)


def board_in_view(
    base_from_board: np.ndarray,
    camera_pose: np.ndarray,
    intrinsics: CameraIntrinsics,
    spec: BoardSpec,
    margin_px: float,
    max_view_angle_deg: float,
) -> bool:
    """Every outer board corner inside the image by `margin_px`, and the printed face towards the camera."""
    cam_from_board = invert(camera_pose) @ base_from_board
    uv = project(board_outline(spec), cam_from_board, intrinsics)
    if not np.all(np.isfinite(uv)):
        return False
    inside = (uv[:, 0] >= margin_px) & (uv[:, 0] <= intrinsics.width - margin_px)
    inside &= (uv[:, 1] >= margin_px) & (uv[:, 1] <= intrinsics.height - margin_px)
    centre = cam_from_board[:3, :3] @ spec.centre + cam_from_board[:3, 3]
    normal_out = -cam_from_board[:3, 2]  # the printed face looks along -z of the board
    cos_view = float(normal_out @ (-centre) / np.linalg.norm(centre))
    return bool(inside.all()) and cos_view >= np.cos(np.radians(max_view_angle_deg))


def _untilted_reference(
    kinematics,
    camera_pose: np.ndarray,
    spec: BoardSpec,
    flange_from_board_inv: np.ndarray,
    q_start: np.ndarray,
    params: PosePlanParams,
) -> np.ndarray:
    """Joints for the board square-on under the camera, at the middle of the sampled region if the arm
    reaches it there, else at the nearest reachable point of a coarse grid around it. Every candidate's
    IK starts here, so all poses stay on one arm branch."""
    view_axis = camera_pose[:3, 2]
    middle = np.array([np.mean(params.offset_x), np.mean(params.offset_y), np.mean(params.distance_range)])
    grid = [
        np.array([x, y, d])
        for x in np.linspace(*params.offset_x, 3)
        for y in np.linspace(*params.offset_y, 3)
        for d in np.linspace(*params.distance_range, 3)
    ]
    failure = None
    for point in sorted(grid, key=lambda p: float(np.linalg.norm(p - middle))):
        centre = camera_pose[:3, 3] + point[2] * view_axis + np.array([point[0], point[1], 0.0])
        untilted = make_pose(camera_pose[:3, :3], centre - camera_pose[:3, :3] @ spec.centre)
        try:
            return kinematics.ik(untilted @ flange_from_board_inv, frame="flange", q_current=q_start)
        except UnreachableError as error:
            failure = failure or error
    raise PosePlanError(f"no untilted board pose under the camera is reachable: {failure}")


def order_by_travel(joints: list[np.ndarray], start: np.ndarray, max_speed: np.ndarray) -> list[int]:
    """Greedy nearest-neighbour tour from `start` in joint travel time (the slowest joint decides)."""
    remaining = list(range(len(joints)))
    order, current = [], np.asarray(start, dtype=float)
    while remaining:
        times = [float(np.max(np.abs(joints[i] - current) / max_speed)) for i in remaining]
        nearest = remaining.pop(int(np.argmin(times)))
        order.append(nearest)
        current = joints[nearest]
    return order


class PosePlanError(TwinError):
    """Too few calibration poses satisfy reach, safety and view at once."""


def plan_poses(
    kinematics,
    camera_pose: np.ndarray,
    intrinsics: CameraIntrinsics,
    spec: BoardSpec,
    q_start: np.ndarray,
    check_configuration: Callable[[np.ndarray], None],
    check_path: Callable[[np.ndarray, np.ndarray], None],
    max_speed: np.ndarray,
    seed: int,
    params: PosePlanParams = PosePlanParams(),
    board_mount: np.ndarray | None = None,
    via_candidates: tuple[np.ndarray, ...] = (),
    twin: TwinCheck | None = None,
    q_end: np.ndarray | None = None,
) -> PosePlan:
    """`params.count` poses in travel order, then to `q_end` (default `q_start`).

    `camera_pose` is only a guess (the config's); `kinematics` a twin.kinematics.Kinematics;
    `check_configuration(q)` raises SafetyError for an unsafe configuration
    (twin.safety.SafetyLimits.check_configuration) and `check_path(q0, q1)` for an unsafe joint move
    (twin.motion.MotionPlanner.plan_joint_move). A move that fails goes through the untilted pose
    or `via_candidates` (e.g. the home pose); a candidate the untilted pose cannot reach by a safe
    move is replaced by another. With `twin` (calibration.twin_check.TwinCheck), candidates where a
    link hides part of the board or the arm collides are replaced too.
    """
    rng = np.random.default_rng(seed)
    mount = nominal_board_mount(spec) if board_mount is None else board_mount
    flange_from_board_inv = invert(mount)
    view_axis = camera_pose[:3, 2]
    poses: list[PlannedPose] = []
    reference = _untilted_reference(kinematics, camera_pose, spec, flange_from_board_inv, q_start, params)
    for _ in range(params.max_candidates):
        if len(poses) == params.count:
            break
        tilt = rng.uniform(-params.spread_deg, params.spread_deg, 3)
        if np.all(np.abs(tilt[:2]) < MIN_TILT_DEG):
            continue
        rotation = camera_pose[:3, :3] @ Rotation.from_euler("xyz", tilt, degrees=True).as_matrix()
        offset = np.array([rng.uniform(*params.offset_x), rng.uniform(*params.offset_y), 0.0])
        centre = camera_pose[:3, 3] + rng.uniform(*params.distance_range) * view_axis + offset
        base_from_board = make_pose(rotation, centre - rotation @ spec.centre)
        if not board_in_view(
            base_from_board, camera_pose, intrinsics, spec, params.image_margin_px, params.max_view_angle_deg
        ):
            continue
        try:
            q = kinematics.ik(base_from_board @ flange_from_board_inv, frame="flange", q_current=reference)
            check_configuration(q)
        except (UnreachableError, SafetyError):
            continue
        if twin is not None and (twin.collisions(q) or not twin.board_visible(q, base_from_board)):
            continue
        if not _path_is_safe(check_path, reference, q):
            continue
        poses.append(PlannedPose(q, base_from_board, tilt))
    if len(poses) < params.count:
        raise PosePlanError(
            f"only {len(poses)} of {params.count} calibration poses are reachable, safe and in view after "
            f"{params.max_candidates} candidates (camera at {np.round(camera_pose[:3, 3], 3).tolist()} m)"
        )
    order = order_by_travel([p.joints for p in poses], q_start, max_speed)
    tour = [poses[i] for i in order]
    detours = (
        [[reference]]
        + [[np.asarray(q, dtype=float)] for q in via_candidates]
        + [[np.asarray(q, dtype=float), reference] for q in via_candidates]
    )
    previous = np.asarray(q_start, dtype=float)
    for pose in tour:
        route = _safe_route(check_path, previous, pose.joints, detours)
        if route is None:
            raise PosePlanError(
                "no safe joint move reaches calibration pose "
                f"{np.round(np.degrees(pose.joints), 1).tolist()} deg, directly or through the untilted pose "
                "or the given via poses"
            )
        pose.via = route
        previous = pose.joints
    end = np.asarray(q_start if q_end is None else q_end, dtype=float)
    return_via = _safe_route(check_path, previous, end, detours)
    if return_via is None:
        raise PosePlanError("no safe joint move leads from the last calibration pose back to the start")
    return PosePlan(tour, return_via)


def _safe_route(
    check_path: Callable[[np.ndarray, np.ndarray], None],
    start: np.ndarray,
    end: np.ndarray,
    detours: list[list[np.ndarray]],
) -> list[np.ndarray] | None:
    """The first of: no via point, then each detour, whose every leg is safe; None if none is."""
    for via in [[], *detours]:
        points = [start, *via, end]
        if all(_path_is_safe(check_path, a, b) for a, b in zip(points[:-1], points[1:], strict=True)):
            return via
    return None


def _path_is_safe(
    check_path: Callable[[np.ndarray, np.ndarray], None], start: np.ndarray, end: np.ndarray
) -> bool:
    try:
        check_path(start, end)
    except (SafetyError, UnreachableError):
        return False
    return True
