"""The calibration file: the camera pose in the Base frame and everything needed to trust or reject it.

JSON, versioned, written atomically (temp file + os.replace). `load_calibration` validates every
field and raises twin.errors.ConfigError naming the file and the bad field, so `twin run` and real
mode fail in one line instead of building heightmaps from a broken pose.

Format (version 1):
  version: 1
  date: ISO 8601 UTC time of the solve
  camera_serial: the camera's serial ("sim" in the twin)
  camera_pose: 4x4 list, camera optical frame (OpenCV: z forward, x right, y down) -> Base frame
  flange_from_board: 4x4 list, the board on the gripper as solved (board frame -> flange frame)
  intrinsics: {width, height, fx, fy, cx, cy} of the colour stream the pose belongs to
  depth_scale: true depth / measured depth (VPG's depth scale; 1 for a perfect camera)
  method: the hand-eye method chosen (by held-out residual)
  residuals: {median_mm, max_mm, median_deg, max_deg, heldout_median_mm, heldout_median_deg,
              heldout_px, reprojection_px, depth_median_mm} summary figures
  poses: per-pose figures, a list of {index, held_out, translation_mm, rotation_deg, corners,
         reprojection_px}
  methods: {name: {error_to_chosen_mm, error_to_chosen_deg, heldout_median_mm, heldout_median_deg,
            heldout_px} or {failed: reason}}
  board: the ChArUco board's parameters (see calibration.board.BoardSpec)
  accepted: whether the residuals were within the thresholds; forced: saved anyway with --force
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calibration.board import BoardSpec
from twin.atomic import write_json_atomic
from twin.errors import ConfigError, read_text_input
from twin.types import CameraIntrinsics

CALIBRATION_VERSION = 1
SUMMARY_KEYS = (
    "median_mm",
    "max_mm",
    "median_deg",
    "max_deg",
    "heldout_median_mm",
    "heldout_median_deg",
    "reprojection_px",
    "depth_median_mm",
)


@dataclass
class Calibration:
    camera_pose: np.ndarray
    intrinsics: CameraIntrinsics
    depth_scale: float
    method: str
    residuals: dict[str, float]
    board: BoardSpec
    camera_serial: str
    date: str
    flange_from_board: np.ndarray = field(default_factory=lambda: np.eye(4))
    poses: list[dict[str, Any]] = field(default_factory=list)
    methods: dict[str, dict[str, Any]] = field(default_factory=dict)
    accepted: bool = True
    forced: bool = False
    source: str = "<memory>"

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": CALIBRATION_VERSION,
            "date": self.date,
            "camera_serial": self.camera_serial,
            "camera_pose": np.asarray(self.camera_pose).tolist(),
            "flange_from_board": np.asarray(self.flange_from_board).tolist(),
            "intrinsics": intrinsics_to_dict(self.intrinsics),
            "depth_scale": self.depth_scale,
            "method": self.method,
            "residuals": dict(self.residuals),
            "poses": self.poses,
            "methods": self.methods,
            "board": self.board.to_dict(),
            "accepted": self.accepted,
            "forced": self.forced,
        }

    def check_matches(self, intrinsics: CameraIntrinsics | None = None, serial: str | None = None) -> None:
        """Raise ConfigError when this calibration belongs to another camera or image size."""
        if serial is not None and self.camera_serial != serial:
            raise ConfigError(
                f"calibration file {self.source}: camera_serial {self.camera_serial!r} does not match "
                f"the connected camera {serial!r}"
            )
        if intrinsics is not None and (self.intrinsics.width, self.intrinsics.height) != (
            intrinsics.width,
            intrinsics.height,
        ):
            raise ConfigError(
                f"calibration file {self.source}: intrinsics are for {self.intrinsics.width}x"
                f"{self.intrinsics.height} images, the camera streams {intrinsics.width}x{intrinsics.height}"
            )


def intrinsics_to_dict(intrinsics: CameraIntrinsics) -> dict[str, Any]:
    return {
        "width": intrinsics.width,
        "height": intrinsics.height,
        "fx": intrinsics.fx,
        "fy": intrinsics.fy,
        "cx": intrinsics.cx,
        "cy": intrinsics.cy,
    }


def write_json_atomically(data: Any, path: str | Path) -> Path:
    """Write JSON so that a reader sees the old file or the new one, never half of one."""
    return write_json_atomic(path, data, indent=1)


def save_calibration(calibration: Calibration, path: str | Path) -> Path:
    return write_json_atomically(calibration.to_dict(), path)


def _number(value: Any, where: str, low: float = -math.inf, high: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: expected a finite number")
    if not low <= value <= high:
        raise ConfigError(f"{where} = {value!r}: expected a value in [{low}, {high}]")
    return float(value)


def _rigid(value: Any, where: str) -> np.ndarray:
    try:
        pose = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a 4x4 list of numbers") from None
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ConfigError(f"{where}: expected a 4x4 list of finite numbers, got shape {pose.shape}")
    rotation = pose[:3, :3]
    if (
        not np.allclose(pose[3], [0, 0, 0, 1])
        or not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6)
        or np.linalg.det(rotation) < 0
    ):
        raise ConfigError(
            f"{where}: not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)"
        )
    return pose


def parse_intrinsics(value: Any, where: str) -> CameraIntrinsics:
    keys = ("width", "height", "fx", "fy", "cx", "cy")
    if not isinstance(value, dict) or set(value) != set(keys):
        raise ConfigError(f"{where}: expected keys {list(keys)}")
    for key in ("width", "height"):
        if isinstance(value[key], bool) or not isinstance(value[key], int) or value[key] <= 0:
            raise ConfigError(f"{where}.{key} = {value[key]!r}: expected a positive integer")
    focal = {k: _number(value[k], f"{where}.{k}", 1.0) for k in ("fx", "fy")}
    return CameraIntrinsics(
        value["width"],
        value["height"],
        focal["fx"],
        focal["fy"],
        _number(value["cx"], f"{where}.cx", 0.0, value["width"]),
        _number(value["cy"], f"{where}.cy", 0.0, value["height"]),
    )


def _field(data: dict, key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in data:
        raise ConfigError(f"missing field {key!r}")
    if not isinstance(data[key], kind):
        expected = "a number" if isinstance(kind, tuple) else f"a JSON {kind.__name__}"
        raise ConfigError(f"field {key!r} = {data[key]!r}: expected {expected}")
    return data[key]


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file; any problem is one ConfigError naming file and field."""
    path = Path(path)
    try:
        data = json.loads(read_text_input(path, "calibration file"))
    except json.JSONDecodeError as error:
        raise ConfigError(f"calibration file {path} is not valid JSON: {error}") from None
    try:
        if not isinstance(data, dict):
            raise ConfigError("expected a JSON object")
        version = data.get("version")
        if version != CALIBRATION_VERSION:
            raise ConfigError(f"field 'version' = {version!r}: this twin reads version {CALIBRATION_VERSION}")
        residuals = _field(data, "residuals", dict)
        for key in SUMMARY_KEYS:
            if key not in residuals:
                raise ConfigError(f"field 'residuals' is missing {key!r}")
            _number(residuals[key], f"residuals.{key}", 0.0)
        calibration = Calibration(
            camera_pose=_rigid(_field(data, "camera_pose", list), "camera_pose"),
            flange_from_board=_rigid(_field(data, "flange_from_board", list), "flange_from_board"),
            intrinsics=parse_intrinsics(_field(data, "intrinsics", dict), "intrinsics"),
            depth_scale=_number(_field(data, "depth_scale", (int, float)), "depth_scale", 0.5, 1.5),
            method=_field(data, "method", str),
            residuals={k: float(v) for k, v in residuals.items()},
            board=BoardSpec.from_dict(_field(data, "board", dict)),
            camera_serial=_field(data, "camera_serial", str),
            date=_field(data, "date", str),
            poses=_field(data, "poses", list),
            methods=_field(data, "methods", dict),
            accepted=_field(data, "accepted", bool),
            forced=_field(data, "forced", bool),
            source=str(path),
        )
    except ConfigError as error:
        raise ConfigError(f"calibration file {path}: {error}") from None
    return calibration
