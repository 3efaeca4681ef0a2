"""Plain data that crosses module boundaries: camera frames, heightmaps, primitives, outcomes.

Conventions used everywhere in the project:
- Positions are metres in the HIWIN controller's Base frame (0.375 m above the arm's mounting face),
  unless a name says otherwise (`_mm`, `_deg`). Joint vectors are radians, J1..J6.
- A heightmap is indexed [row, col]: col grows with Base x (col 0 at workspace x_min), row grows with
  Base y (row 0 at workspace y_min). Heights are metres above the table top.
- A primitive's angle phi is measured in the Base xy-plane from +x towards +y. A push moves the
  closed gripper along (cos phi, sin phi); a grasp closes the jaws along (cos phi, sin phi).
  Rotation bin k of N means phi = k * 2 pi / N.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

PrimitiveKind = Literal["push", "grasp"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an undistorted image (the D415 colour stream has zero distortion)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class RGBDFrame:
    """One camera frame: colour (H, W, 3) uint8, depth (H, W) float32 metres along the optical
    axis with 0 where the camera measured nothing, its intrinsics and a timestamp in seconds."""

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    timestamp: float


@dataclass(frozen=True)
class Workspace:
    """The axis-aligned box in the Base frame that heightmaps cover and tools may enter."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    table_z: float  # table top height in the Base frame
    z_max: float  # highest point a tool may reach inside the box, in the Base frame

    def contains_xy(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


@dataclass
class Heightmaps:
    """Colour (H, W, 3) uint8 and depth (H, W) float32 heightmaps over a workspace."""

    color: np.ndarray
    depth: np.ndarray
    workspace: Workspace

    @property
    def resolution(self) -> float:
        """Metres per pixel along x (the maps are square over a square workspace)."""
        return (self.workspace.x_max - self.workspace.x_min) / self.depth.shape[1]


@dataclass(frozen=True)
class Primitive:
    """A motion primitive at a position (Base frame, metres) and angle phi (radians)."""

    kind: PrimitiveKind
    position: tuple[float, float, float]
    angle: float
    pixel: tuple[int, int] | None = None  # (row, col) in the heightmap it was chosen from
    rotation: int | None = None  # rotation bin it was chosen from


@dataclass
class Outcome:
    """What executing a primitive did. `refused` means the arm never moved (reason says why)."""

    primitive: Primitive
    success: bool
    reward: float
    refused: bool = False
    reason: str = ""
    gripper_width: float | None = None  # metres, after closing and lifting (grasps)
    changed_pixels: int | None = None  # heightmap pixels changed by the action (pushes)
    sim_time: float = 0.0  # simulated seconds the primitive took
    info: dict = field(default_factory=dict)
