"""Finding the ChArUco board in a colour image and its pose in the camera frame (corners + PnP)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration.board import BoardSpec
from calibration.transforms import from_rvec_tvec
from twin.errors import TwinError
from twin.types import CameraIntrinsics

MIN_CORNERS = 8  # fewer corners than this and the PnP pose is too weak to calibrate with
MAX_REPROJECTION_PX = 1.0  # a clean ChArUco view reprojects to ~0.1-0.3 px; above 1 px it is suspect


class BoardNotFoundError(TwinError):
    """The board is not in the image, or too little of it is visible to trust a pose."""


@dataclass
class BoardView:
    """One detection: corner ids (N,), their image points (N, 2) and board points (N, 3), the board
    pose in the camera optical frame (4x4, board -> camera) and the RMS reprojection error in pixels."""

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    cam_from_board: np.ndarray
    reprojection_px: float


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image


def detect_corners(
    image: np.ndarray, spec: BoardSpec, min_corners: int = MIN_CORNERS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ChArUco corner ids (N,), image points (N, 2) and board points (N, 3); no intrinsics needed."""
    board = spec.cv_board()
    corners, ids, _, marker_ids = cv2.aruco.CharucoDetector(board).detectBoard(_grey(image))
    found = 0 if ids is None else len(ids)
    if found < min_corners:
        markers = 0 if marker_ids is None else len(marker_ids)
        raise BoardNotFoundError(
            f"ChArUco board ({spec.squares_x}x{spec.squares_y}, {spec.dictionary}) not found: "
            f"{found} corners and {markers} markers seen, need at least {min_corners} corners"
        )
    if board.checkCharucoCornersCollinear(ids):
        raise BoardNotFoundError(f"the {found} board corners seen lie on one line: no pose")
    object_points, image_points = board.matchImagePoints(corners, ids)
    return (
        np.asarray(ids).reshape(-1).astype(int),
        image_points.reshape(-1, 2).astype(float),
        object_points.reshape(-1, 3).astype(float),
    )


def detect_board(
    image: np.ndarray,
    spec: BoardSpec,
    intrinsics: CameraIntrinsics,
    min_corners: int = MIN_CORNERS,
    max_reprojection_px: float = MAX_REPROJECTION_PX,
) -> BoardView:
    """Detect the board's corners and solve its pose; raise BoardNotFoundError saying what failed."""
    ids, image_points, object_points = detect_corners(image, spec, min_corners)
    found = len(ids)
    camera_matrix = intrinsics.matrix
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, camera_matrix, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise BoardNotFoundError(f"PnP failed on {found} board corners")
    rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, camera_matrix, None, rvec, tvec)
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, camera_matrix, None)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points) ** 2, axis=1))))
    if error > max_reprojection_px:
        raise BoardNotFoundError(
            f"board pose reprojects to {error:.2f} px RMS over {found} corners "
            f"(limit {max_reprojection_px} px)"
        )
    return BoardView(
        ids=ids,
        image_points=image_points,
        object_points=object_points,
        cam_from_board=from_rvec_tvec(rvec, tvec),
        reprojection_px=error,
    )
