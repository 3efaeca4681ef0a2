"""Camera images of the board at a known pose, drawn by a homography (no simulator needed).

Used to test detection and the solvers against exact ground truth; the MuJoCo rig
(calibration.sim_rig) is the realistic path.
"""

from __future__ import annotations

import cv2
import numpy as np

from calibration.board import BoardSpec, board_image
from twin.types import CameraIntrinsics

PIXELS_PER_SQUARE = 80
MARGIN_SQUARES = 0.5


def render_board_view(
    spec: BoardSpec,
    intrinsics: CameraIntrinsics,
    cam_from_board: np.ndarray,
    background: int = 110,
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of the printed board seen by a pinhole camera at `cam_from_board`."""
    sheet = board_image(spec, PIXELS_PER_SQUARE, MARGIN_SQUARES)
    metres_per_pixel = spec.square_length / PIXELS_PER_SQUARE
    offset = (0.5 - MARGIN_SQUARES * PIXELS_PER_SQUARE) * metres_per_pixel
    sheet_to_board = np.array([[metres_per_pixel, 0, offset], [0, metres_per_pixel, offset], [0, 0, 1.0]])
    pose = np.asarray(cam_from_board, dtype=float)
    plane = np.c_[pose[:3, 0], pose[:3, 1], pose[:3, 3]]
    homography = intrinsics.matrix @ plane @ sheet_to_board
    image = cv2.warpPerspective(
        sheet,
        homography,
        (intrinsics.width, intrinsics.height),
        flags=cv2.INTER_AREA,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    image = image.astype(float)
    if noise_sigma > 0:
        image += (rng or np.random.default_rng(0)).normal(0.0, noise_sigma, image.shape)
    return np.repeat(np.clip(image, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)
