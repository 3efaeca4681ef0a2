"""Hand-eye solving: every OpenCV method for a fixed or an arm-mounted camera, residuals, refinement.

Every setup is written as A_i U = V C_i with A_i = base <- flange from the arm's kinematics:
- eye_to_hand (the cell: camera fixed, board on the gripper): C_i = camera <- board (PnP),
  U = flange <- board, V = base <- camera (the result we want).
- eye_in_hand (camera on the flange, board fixed): C_i = board <- camera,
  U = flange <- camera, V = base <- board.
OpenCV's calibrateHandEye solves G_i Z T_i = const; we pass G_i = inv(A_i), T_i = C_i so Z = V
(the "pass base->gripper for a fixed camera" trick, in both directions). calibrateRobotWorldHandEye
solves Aw_i X = Z Bw_i; we pass Aw_i = C_i, Bw_i = A_i so X = inv(U) and Z = inv(V).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

from calibration.transforms import from_vector, invert, make_pose, mean_pose, rotation_angle_deg
from twin.errors import TwinError

Setup = Literal["eye_to_hand", "eye_in_hand"]

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {
    "shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI,
}
METHODS = (*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS)
MIN_POSES = 3


class SolveError(TwinError):
    """A hand-eye method could not produce a finite, proper rigid transform."""


@dataclass
class HandEyeSolution:
    """fixed = V (eye-to-hand: base <- camera), mounted = U (eye-to-hand: flange <- board)."""

    method: str
    setup: Setup
    fixed: np.ndarray
    mounted: np.ndarray


def _measured(cam_from_board: list[np.ndarray], setup: Setup) -> list[np.ndarray]:
    if setup == "eye_to_hand":
        return [np.asarray(c, dtype=float) for c in cam_from_board]
    if setup == "eye_in_hand":
        return [invert(np.asarray(c, dtype=float)) for c in cam_from_board]
    raise SolveError(f"setup {setup!r}: expected 'eye_to_hand' or 'eye_in_hand'")


def _check_rigid(pose: np.ndarray, method: str) -> np.ndarray:
    rotation = pose[:3, :3]
    if not np.all(np.isfinite(pose)):
        raise SolveError(f"method {method} returned a non-finite transform")
    if abs(np.linalg.det(rotation) - 1.0) > 1e-3 or not np.allclose(
        rotation.T @ rotation, np.eye(3), atol=1e-3
    ):
        raise SolveError(f"method {method} returned a rotation that is not orthonormal")
    return pose


def solve_hand_eye(
    base_from_flange: list[np.ndarray],
    cam_from_board: list[np.ndarray],
    method: str,
    setup: Setup = "eye_to_hand",
) -> HandEyeSolution:
    """Solve A_i U = V C_i with one OpenCV method (see the module docstring for the frames)."""
    if len(base_from_flange) != len(cam_from_board):
        raise SolveError(f"{len(base_from_flange)} arm poses but {len(cam_from_board)} board poses")
    if len(base_from_flange) < MIN_POSES:
        raise SolveError(f"{len(base_from_flange)} poses: a hand-eye solve needs at least {MIN_POSES}")
    arm = [np.asarray(a, dtype=float) for a in base_from_flange]
    measured = _measured(cam_from_board, setup)
    try:
        fixed, mounted = _solve_with_opencv(arm, measured, method)
    except cv2.error as error:  # OpenCV asserts on degenerate data (e.g. a null rotation determinant)
        raise SolveError(f"method {method}: OpenCV failed: {str(error).strip().splitlines()[-1]}") from None
    return HandEyeSolution(method, setup, fixed, mounted)


def _solve_with_opencv(
    arm: list[np.ndarray], measured: list[np.ndarray], method: str
) -> tuple[np.ndarray, np.ndarray]:
    """(V, U) of A_i U = V C_i with one OpenCV method."""
    if method in HAND_EYE_METHODS:
        inverse_arm = [invert(a) for a in arm]
        rotation, translation = cv2.calibrateHandEye(
            [a[:3, :3] for a in inverse_arm],
            [a[:3, 3].reshape(3, 1) for a in inverse_arm],
            [c[:3, :3] for c in measured],
            [c[:3, 3].reshape(3, 1) for c in measured],
            method=HAND_EYE_METHODS[method],
        )
        fixed = _check_rigid(make_pose(rotation, translation), method)
        mounted = mean_pose([ia @ fixed @ c for ia, c in zip(inverse_arm, measured, strict=True)])
    elif method in ROBOT_WORLD_METHODS:
        r_x, t_x, r_z, t_z = cv2.calibrateRobotWorldHandEye(
            [c[:3, :3] for c in measured],
            [c[:3, 3].reshape(3, 1) for c in measured],
            [a[:3, :3] for a in arm],
            [a[:3, 3].reshape(3, 1) for a in arm],
            method=ROBOT_WORLD_METHODS[method],
        )
        mounted = invert(_check_rigid(make_pose(r_x, t_x), method))
        fixed = invert(_check_rigid(make_pose(r_z, t_z), method))
    else:
        raise SolveError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    return fixed, mounted


@dataclass
class PoseResidual:
    """How far the arm's and the camera's estimates of one view disagree under a solution."""

    translation_mm: float  # RMS distance over the given points
    rotation_deg: float


def pose_residuals(
    solution: HandEyeSolution,
    base_from_flange: list[np.ndarray],
    cam_from_board: list[np.ndarray],
    points: np.ndarray | None = None,
) -> list[PoseResidual]:
    """Per view: A_i U against V C_i, compared at `points` (in U's source frame: board corners for
    eye-to-hand) and as a rotation angle. Zero for a perfect solution and perfect data."""
    points = np.zeros((1, 3)) if points is None else np.asarray(points, dtype=float).reshape(-1, 3)
    homogeneous = np.c_[points, np.ones(len(points))].T
    residuals = []
    for arm, measured in zip(base_from_flange, _measured(cam_from_board, solution.setup), strict=True):
        via_arm = np.asarray(arm) @ solution.mounted
        via_camera = solution.fixed @ measured
        distances = np.linalg.norm((via_arm @ homogeneous - via_camera @ homogeneous)[:3], axis=0)
        residuals.append(
            PoseResidual(
                translation_mm=float(np.sqrt(np.mean(distances**2)) * 1000.0),
                rotation_deg=rotation_angle_deg(via_camera[:3, :3].T @ via_arm[:3, :3]),
            )
        )
    return residuals


def refine_by_reprojection(
    solution: HandEyeSolution,
    base_from_flange: list[np.ndarray],
    object_points: list[np.ndarray],
    image_points: list[np.ndarray],
    camera_matrix: np.ndarray,
) -> HandEyeSolution:
    """Eye-to-hand only: adjust both unknowns to minimise the corners' reprojection error in pixels
    over every view at once (the maximum-likelihood fit under image noise), starting at `solution`.
    The closed-form methods minimise algebraic errors on noisy PnP poses, whose depth is the
    weakest part; the image points are what the camera actually measured."""
    if solution.setup != "eye_to_hand":
        raise SolveError("reprojection refinement is implemented for eye_to_hand only")
    arm = [np.asarray(a, dtype=float) for a in base_from_flange]
    fx, fy, cx, cy = camera_matrix[0, 0], camera_matrix[1, 1], camera_matrix[0, 2], camera_matrix[1, 2]

    # Parametrised as small corrections of the start, which keeps rotation vectors far from pi.
    def unknowns(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return solution.fixed @ from_vector(params[:6]), solution.mounted @ from_vector(params[6:])

    def residual(params: np.ndarray) -> np.ndarray:
        base_from_cam, flange_from_board = unknowns(params)
        cam_from_base = invert(base_from_cam)
        out = []
        for a, obj, img in zip(arm, object_points, image_points, strict=True):
            cam_from_board = cam_from_base @ a @ flange_from_board
            p = obj @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
            u = fx * p[:, 0] / p[:, 2] + cx
            v = fy * p[:, 1] / p[:, 2] + cy
            out.append(np.c_[u - img[:, 0], v - img[:, 1]].ravel())
        return np.concatenate(out)

    result = least_squares(residual, np.zeros(12), method="lm", x_scale="jac")
    if not result.success:
        raise SolveError(f"reprojection refinement did not converge: {result.message}")
    fixed, mounted = unknowns(result.x)
    return HandEyeSolution(f"{solution.method}+reprojection", solution.setup, fixed, mounted)
