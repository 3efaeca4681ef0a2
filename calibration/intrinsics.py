"""Estimating the colour camera's pinhole intrinsics from board views, for users who do not trust
the factory values (`twin calibrate intrinsics`).

The D415's colour stream is undistorted (factory distortion coefficients are 0), so by default only
fx, fy, cx, cy are estimated; the tilted views of the calibration tour give the focal length its
leverage. The result is compared against the camera's own (factory) values.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from calibration.analysis import Sample
from calibration.calib_file import intrinsics_to_dict, parse_intrinsics, write_json_atomically
from twin.errors import ConfigError, TwinError, read_text_input
from twin.types import CameraIntrinsics

MIN_INTRINSICS_VIEWS = 6
NO_DISTORTION = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3


def estimate_intrinsics(samples: list[Sample], factory: CameraIntrinsics) -> tuple[CameraIntrinsics, float]:
    """(intrinsics, RMS reprojection px) from the corners of every view, starting at the factory values."""
    if len(samples) < MIN_INTRINSICS_VIEWS:
        raise TwinError(
            f"{len(samples)} board views: estimating intrinsics needs at least {MIN_INTRINSICS_VIEWS}"
        )
    objects = [s.view.object_points.astype(np.float32) for s in samples]
    images = [s.view.image_points.astype(np.float32) for s in samples]
    rms, matrix, _, _, _ = cv2.calibrateCamera(
        objects,
        images,
        (factory.width, factory.height),
        factory.matrix.copy(),
        np.zeros(5),
        flags=cv2.CALIB_USE_INTRINSIC_GUESS | NO_DISTORTION,
    )
    estimate = CameraIntrinsics(
        factory.width,
        factory.height,
        float(matrix[0, 0]),
        float(matrix[1, 1]),
        float(matrix[0, 2]),
        float(matrix[1, 2]),
    )
    return estimate, float(rms)


def write_intrinsics(intrinsics: CameraIntrinsics, rms_px: float, views: int, path: str | Path) -> Path:
    """{"intrinsics": {...}, "rms_px", "views"} as JSON, written atomically."""
    return write_json_atomically(
        {"intrinsics": intrinsics_to_dict(intrinsics), "rms_px": rms_px, "views": views}, path
    )


def load_intrinsics(path: str | Path) -> CameraIntrinsics:
    """Read a file written by write_intrinsics; ConfigError naming the file and field otherwise."""
    path = Path(path)
    text = read_text_input(path, "intrinsics file")
    try:
        data = json.loads(text)
        if not isinstance(data, dict) or "intrinsics" not in data:
            raise ConfigError("missing field 'intrinsics'")
        return parse_intrinsics(data["intrinsics"], "intrinsics")
    except json.JSONDecodeError as error:
        raise ConfigError(f"intrinsics file {path} is not valid JSON: {error}") from None
    except ConfigError as error:
        raise ConfigError(f"intrinsics file {path}: {error}") from None
