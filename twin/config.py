"""The cell config: one TOML file holding every placement and limit (see twin/data/cell.toml).

Each TOML table maps onto a frozen dataclass; an unknown or missing key, or a value of the wrong
shape, is a ConfigError naming the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_type_hints

import numpy as np

from twin import DATA_DIR
from twin.errors import ConfigError
from twin.types import CameraIntrinsics, Workspace

DEFAULT_CELL_FILE = DATA_DIR / "cell.toml"


@dataclass(frozen=True)
class WorkspaceConfig:
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    table_z: float
    z_max: float
    heightmap_size: int

    @property
    def bounds(self) -> Workspace:
        return Workspace(self.x_min, self.x_max, self.y_min, self.y_max, self.table_z, self.z_max)


@dataclass(frozen=True)
class CameraConfig:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    depth_min: float
    depth_max: float
    baseline: float

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    @property
    def pose(self) -> np.ndarray:
        """4x4 camera-optical-frame to Base transform."""
        pose = np.eye(4)
        pose[:3, :3] = rotation_from_rpy(np.radians(self.rpy_deg))
        pose[:3, 3] = self.position
        return pose


@dataclass(frozen=True)
class RobotConfig:
    tcp_offset: float
    home_deg: tuple[float, ...]
    park_deg: tuple[float, ...]


@dataclass(frozen=True)
class BinConfig:
    center: tuple[float, float]
    size: tuple[float, float]
    wall_height: float


@dataclass(frozen=True)
class SafetyConfig:
    tool_box_min: tuple[float, float, float]
    tool_box_max: tuple[float, float, float]
    link_floor_z: float
    max_override_pct: float
    max_joint_speed_deg_s: tuple[float, ...]
    watchdog_s: float  # real mode: no fresh joint state for this long stops the arm


@dataclass(frozen=True)
class CellConfig:
    workspace: WorkspaceConfig
    camera: CameraConfig
    robot: RobotConfig
    bin: BinConfig
    safety: SafetyConfig
    source: str = "<defaults>"


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention, from radians."""
    roll, pitch, yaw = rpy
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _coerce(value: Any, expected: Any, where: str) -> Any:
    if expected is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        return float(value)
    if expected is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        return value
    if expected is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        return value
    origin_args = getattr(expected, "__args__", None)
    if origin_args is not None:  # tuple[float, float] or tuple[float, ...]
        if not isinstance(value, list):
            raise ConfigError(f"{where} = {value!r}: expected a list")
        if origin_args[-1] is not Ellipsis and len(value) != len(origin_args):
            raise ConfigError(f"{where} = {value!r}: expected {len(origin_args)} numbers")
        return tuple(_coerce(v, origin_args[0], where) for v in value)
    raise ConfigError(f"{where}: unsupported type {expected}")


def _build(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.name != "source"}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ConfigError(f"[{where}] has unknown key {unknown[0]!r}; expected one of {sorted(names)}")
    missing = sorted(names - set(table))
    if missing:
        raise ConfigError(f"[{where}] is missing key {missing[0]!r}")
    values = {}
    for name in names:
        expected = hints[name]
        if dataclasses.is_dataclass(expected):
            values[name] = _build(expected, table[name], name)
        else:
            values[name] = _coerce(table[name], expected, f"{where}.{name}")
    return cls(**values)


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """Read a cell file (the shipped defaults when path is None)."""
    path = Path(path) if path is not None else DEFAULT_CELL_FILE
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"cell file {path} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"cell file {path} is not valid TOML: {error}") from None
    try:
        config = _build(CellConfig, data, "cell")
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    return dataclasses.replace(config, source=str(path))
