"""Fixed scenes ("arrangements") stored as JSON files, e.g. the shipped packed scenes in
twin/data/arrangements/.

File format (one JSON object; lengths in metres, positions in the Base frame, yaw in degrees):

    {
      "format": "twin-arrangement/1",
      "name": "cubes-2x2",                      # optional; defaults to the file's stem
      "description": "four cubes in a square",  # optional
      "objects": [
        {"shape": "cube",                       # cube | cuboid | cylinder | prism | arch
         "size": [0.025, 0.025, 0.025],         # bounding box x, y, z of the object's own frame
         "pose": [0.0, 0.42, 30.0],             # x, y of its centre, yaw about +z in degrees
         "color": [0.9, 0.1, 0.1],              # RGB in 0..1 (optional: distinct colours if absent)
         "lying": false}                        # optional, cylinders only: on its curved side
      ]
    }

`size` follows twin.sim.objects: cube [e, e, e]; cuboid [length, width, height]; cylinder
[diameter, diameter, height]; prism [base, length, height]; arch [length, depth, height]. Objects
start resting on the table at their pose; packed scenes put them about 0.2 mm apart (touching, with
no initial overlap for the physics to push apart). Any malformed file is a ConfigError naming the
file and the bad key or value.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin import DATA_DIR
from twin.atomic import write_text_atomic
from twin.errors import ConfigError
from twin.sim.objects import ObjectSpec, distinct_colors, validate_size
from twin.types import Workspace

ARRANGEMENTS_DIR = DATA_DIR / "arrangements"
FORMAT = "twin-arrangement/1"
_TOP_KEYS = {"format", "name", "description", "objects"}
_OBJECT_KEYS = {"shape", "size", "pose", "color", "lying"}


@dataclass(frozen=True)
class ArrangedObject:
    """An object and where it rests: centre x, y (metres, Base frame) and yaw (radians)."""

    object: ObjectSpec
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class Arrangement:
    name: str
    description: str
    objects: tuple[ArrangedObject, ...]


def list_arrangements() -> list[str]:
    """Names of the shipped arrangements."""
    return sorted(p.stem for p in ARRANGEMENTS_DIR.glob("*.json"))


def arrangement_path(name_or_path: str | Path) -> Path:
    """A shipped arrangement's file by name, or the given file path."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".json" or candidate.exists():
        return candidate
    path = ARRANGEMENTS_DIR / f"{name_or_path}.json"
    if not path.exists():
        shipped = ", ".join(list_arrangements())
        raise ConfigError(f"no arrangement named {str(name_or_path)!r}; shipped: {shipped}")
    return path


def _numbers(value: Any, count: int, where: str) -> tuple[float, ...]:
    def is_number(v: Any) -> bool:
        return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)

    if not isinstance(value, list) or len(value) != count or not all(is_number(v) for v in value):
        raise ConfigError(f"{where} = {json.dumps(value)}: expected a list of {count} numbers")
    return tuple(float(v) for v in value)


def _parse_object(raw: Any, where: str, default_color: tuple[float, float, float]) -> ArrangedObject:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} = {json.dumps(raw)}: expected an object with keys {sorted(_OBJECT_KEYS)}")
    unknown = sorted(set(raw) - _OBJECT_KEYS)
    if unknown:
        raise ConfigError(f"{where} has unknown key {unknown[0]!r}; expected keys {sorted(_OBJECT_KEYS)}")
    for key in ("shape", "size", "pose"):
        if key not in raw:
            raise ConfigError(f"{where} is missing key {key!r}")
    shape, size = raw["shape"], _numbers(raw["size"], 3, f"{where}.size")
    problem = validate_size(shape, size) if isinstance(shape, str) else f"shape {shape!r} is not a string"
    if problem:
        raise ConfigError(f"{where}: {problem}")
    x, y, yaw_deg = _numbers(raw["pose"], 3, f"{where}.pose")
    color = _numbers(raw["color"], 3, f"{where}.color") if "color" in raw else default_color
    if any(not 0.0 <= c <= 1.0 for c in color):
        raise ConfigError(f"{where}.color = {list(color)}: expected RGB values in 0..1")
    lying = raw.get("lying", False)
    if not isinstance(lying, bool) or (lying and shape != "cylinder"):
        raise ConfigError(f"{where}.lying = {json.dumps(lying)}: expected true or false (cylinders only)")
    return ArrangedObject(ObjectSpec(shape, size, color, lying), x, y, math.radians(yaw_deg))


def parse_arrangement(data: Any, name: str) -> Arrangement:
    """An Arrangement from decoded JSON; ConfigError (without the file name) when malformed."""
    if not isinstance(data, dict):
        raise ConfigError("expected a JSON object at the top level")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r}; expected keys {sorted(_TOP_KEYS)}")
    if data.get("format", FORMAT) != FORMAT:
        raise ConfigError(f"format = {json.dumps(data['format'])}: expected {FORMAT!r}")
    objects = data.get("objects")
    if not isinstance(objects, list) or not objects:
        raise ConfigError(f"objects = {json.dumps(objects)}: expected a non-empty list")
    colors = distinct_colors(len(objects), np.random.default_rng(0))
    parsed = tuple(_parse_object(raw, f"objects[{i}]", colors[i]) for i, raw in enumerate(objects))
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"{key} = {json.dumps(data[key])}: expected a string")
    return Arrangement(data.get("name", name), data.get("description", ""), parsed)


def check_inside(arrangement: Arrangement, workspace: Workspace) -> None:
    """ConfigError when an object's footprint (its bounding box at its yaw) leaves the workspace."""
    for i, item in enumerate(arrangement.objects):
        ex, ey, _ = item.object.extents
        c, s = abs(math.cos(item.yaw)), abs(math.sin(item.yaw))
        half_x, half_y = (ex * c + ey * s) / 2, (ex * s + ey * c) / 2
        if not (workspace.x_min <= item.x - half_x and item.x + half_x <= workspace.x_max
                and workspace.y_min <= item.y - half_y and item.y + half_y <= workspace.y_max):
            raise ConfigError(
                f"objects[{i}].pose = [{item.x}, {item.y}, ...]: its footprint leaves the workspace "
                f"x {workspace.x_min}..{workspace.x_max}, y {workspace.y_min}..{workspace.y_max}")


def load_arrangement(name_or_path: str | Path, workspace: Workspace | None = None) -> Arrangement:
    """Read a shipped arrangement (by name) or a file; with `workspace`, also check it fits."""
    path = arrangement_path(name_or_path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"arrangement file {path} does not exist") from None
    except json.JSONDecodeError as error:
        raise ConfigError(f"{path}: not valid JSON: {error}") from None
    try:
        arrangement = parse_arrangement(data, path.stem)
        if workspace is not None:
            check_inside(arrangement, workspace)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    return arrangement


def arrangement_to_dict(arrangement: Arrangement) -> dict:
    return {
        "format": FORMAT,
        "name": arrangement.name,
        "description": arrangement.description,
        "objects": [
            {"shape": a.object.shape, "size": [round(s, 6) for s in a.object.size],
             "pose": [round(a.x, 6), round(a.y, 6), round(math.degrees(a.yaw), 4)],
             "color": [round(c, 4) for c in a.object.color],
             **({"lying": True} if a.object.lying else {})}
            for a in arrangement.objects
        ],
    }


def arrangement_to_json(arrangement: Arrangement) -> str:
    """The file text: header keys first, then one line per object (easy to read and diff)."""
    data = arrangement_to_dict(arrangement)
    header = "".join(f'  "{key}": {json.dumps(data[key])},\n' for key in ("format", "name", "description"))
    objects = ",\n".join(f"    {json.dumps(obj)}" for obj in data["objects"])
    return f'{{\n{header}  "objects": [\n{objects}\n  ]\n}}\n'


def save_arrangement(arrangement: Arrangement, path: str | Path) -> Path:
    """Write an arrangement file atomically (temp file + rename)."""
    return write_text_atomic(path, arrangement_to_json(arrangement))
