"""The cell config: one TOML file holding every placement and limit (see twin/data/cell.toml).

Each TOML table maps onto a frozen dataclass; an unknown or missing key, a value of the wrong
shape, a value that is not finite or outside its field's range (`_in(lo, hi)` below, the documented
range), or a broken relation between values (`_check_relations`) is a ConfigError naming the file,
the key, the value and what was expected. TOML reads `nan` and `inf` as floats, and every
comparison with NaN is false: unchecked, one would silently switch a safety limit off.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

import numpy as np

from twin import DATA_DIR
from twin.errors import ConfigError, read_text_input
from twin.types import CameraIntrinsics, Workspace

DEFAULT_CELL_FILE = DATA_DIR / "cell.toml"
JOINTS = 6  # the RA605's


def _in(lo: float, hi: float, unit: str = "") -> Any:
    """A field whose value (each value, for a list) must be finite and within [lo, hi]."""
    return field(metadata={"range": (lo, hi), "unit": unit})


@dataclass(frozen=True)
class WorkspaceConfig:
    x_min: float = _in(-1.0, 1.0, "m")
    x_max: float = _in(-1.0, 1.0, "m")
    y_min: float = _in(-1.0, 1.0, "m")
    y_max: float = _in(-1.0, 1.0, "m")
    table_z: float = _in(-1.0, 0.0, "m")
    z_max: float = _in(-1.0, 1.0, "m")
    heightmap_size: int = _in(16, 1024, "pixels")

    @property
    def bounds(self) -> Workspace:
        return Workspace(self.x_min, self.x_max, self.y_min, self.y_max, self.table_z, self.z_max)


@dataclass(frozen=True)
class CameraConfig:
    width: int = _in(16, 4096, "pixels")
    height: int = _in(16, 4096, "pixels")
    fx: float = _in(1.0, 10000.0, "pixels")
    fy: float = _in(1.0, 10000.0, "pixels")
    cx: float = _in(0.0, 4096.0, "pixels")
    cy: float = _in(0.0, 4096.0, "pixels")
    position: tuple[float, float, float] = _in(-2.0, 2.0, "m")
    rpy_deg: tuple[float, float, float] = _in(-360.0, 360.0, "deg")
    depth_min: float = _in(0.01, 10.0, "m")
    depth_max: float = _in(0.01, 20.0, "m")
    baseline: float = _in(0.001, 1.0, "m")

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
    tcp_offset: float = _in(0.0, 0.5, "m")
    home_deg: tuple[float, ...] = _in(-360.0, 360.0, "deg")
    park_deg: tuple[float, ...] = _in(-360.0, 360.0, "deg")


@dataclass(frozen=True)
class BinConfig:
    center: tuple[float, float] = _in(-2.0, 2.0, "m")
    size: tuple[float, float] = _in(0.01, 2.0, "m")
    wall_height: float = _in(0.0, 1.0, "m")


@dataclass(frozen=True)
class SafetyConfig:
    tool_box_min: tuple[float, float, float] = _in(-2.0, 2.0, "m")
    tool_box_max: tuple[float, float, float] = _in(-2.0, 2.0, "m")
    link_floor_z: float = _in(-2.0, 2.0, "m")
    max_override_pct: float = _in(1.0, 100.0, "%")
    max_joint_speed_deg_s: tuple[float, ...] = _in(1.0, 1000.0, "deg/s")
    watchdog_s: float = _in(0.01, 10.0, "s")  # real mode: no fresh joint state for this long stops the arm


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
    for spec in dataclasses.fields(cls):
        if spec.name not in names:
            continue
        expected = hints[spec.name]
        if dataclasses.is_dataclass(expected):
            values[spec.name] = _build(expected, table[spec.name], spec.name)
        else:
            values[spec.name] = _coerce(table[spec.name], expected, f"{where}.{spec.name}")
            _check_range(values[spec.name], spec, f"{where}.{spec.name}")
    return cls(**values)


def _check_range(value: Any, spec: dataclasses.Field, where: str) -> None:
    if "range" not in spec.metadata:
        return
    lo, hi = spec.metadata["range"]
    unit = f" {spec.metadata['unit']}" if spec.metadata["unit"] else ""
    items = [(where, value)] if not isinstance(value, tuple) else [
        (f"{where}[{i}]", v) for i, v in enumerate(value)]
    for key, item in items:
        if not (math.isfinite(item) and lo <= item <= hi):
            raise ConfigError(f"{key} = {item!r}: expected a finite number in [{lo:g}, {hi:g}]{unit}")


def _check_relations(config: CellConfig) -> None:
    """What must hold between values: boxes the right way round, no limit below the table top,
    the principal point inside the image, a value per joint."""
    ws, camera, safety = config.workspace, config.camera, config.safety
    pairs = [("workspace.x_min", ws.x_min, "workspace.x_max", ws.x_max),
             ("workspace.y_min", ws.y_min, "workspace.y_max", ws.y_max),
             ("workspace.table_z", ws.table_z, "workspace.z_max", ws.z_max),
             ("camera.depth_min", camera.depth_min, "camera.depth_max", camera.depth_max),
             ("camera.cx", camera.cx, "camera.width", camera.width),
             ("camera.cy", camera.cy, "camera.height", camera.height)]
    pairs += [(f"safety.tool_box_min[{i}]", lo, f"safety.tool_box_max[{i}]", hi)
              for i, (lo, hi) in enumerate(zip(safety.tool_box_min, safety.tool_box_max, strict=True))]
    for low_key, low, high_key, high in pairs:
        if not low < high:
            raise ConfigError(f"{low_key} = {low!r}: expected below {high_key} = {high!r}")
    for key, value in [("safety.link_floor_z", safety.link_floor_z),
                       ("safety.tool_box_min[2]", safety.tool_box_min[2])]:
        if value < ws.table_z:
            raise ConfigError(f"{key} = {value!r}: expected at or above the table top "
                              f"(workspace.table_z = {ws.table_z!r})")
    for key, values in [("robot.home_deg", config.robot.home_deg), ("robot.park_deg", config.robot.park_deg),
                        ("safety.max_joint_speed_deg_s", safety.max_joint_speed_deg_s)]:
        if len(values) != JOINTS:
            raise ConfigError(f"{key} = {list(values)!r}: expected {JOINTS} values, one per joint")


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """Read a cell file (the shipped defaults when path is None)."""
    path = Path(path) if path is not None else DEFAULT_CELL_FILE
    try:
        data = tomllib.loads(read_text_input(path, "cell file"))
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"cell file {path} is not valid TOML: {error}") from None
    try:
        config = _build(CellConfig, data, "cell")
        _check_relations(config)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    return dataclasses.replace(config, source=str(path))
