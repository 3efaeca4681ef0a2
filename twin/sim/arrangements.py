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
no initial overlap for the physics to push apart). The format's JSON Schema is
twin/data/schemas/twin-arrangement-1.schema.json; every file is checked against it, then for what
it cannot say (a cube's equal sides, a cylinder's round section). Any malformed file is a
ConfigError naming the file, the bad key, its value and what was expected.
"""

from __future__ import annotations

import functools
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


SCHEMA_PATH = DATA_DIR / "schemas" / "twin-arrangement-1.schema.json"


@functools.cache
def _validator() -> Any:
    import jsonschema  # only where a file is read: not on `twin --help`

    return jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))


def _where(path: list[str | int]) -> str:
    """objects[1].size for the path ["objects", 1, "size"]."""
    return "".join(f"[{key}]" if isinstance(key, int) else f".{key}" for key in path).lstrip(".")


def _schema_fault(data: Any) -> str | None:
    """The most relevant fault the schema finds, as one line naming the key, its value and what was expected
    (the schema's description of the nearest described key), or None."""
    import jsonschema

    error = jsonschema.exceptions.best_match(_validator().iter_errors(data))
    if error is None:
        return None
    path = list(error.absolute_path)
    where = _where(path) or "the top level"
    if error.validator == "additionalProperties":
        expected = sorted(error.schema["properties"])
        unknown = sorted(set(error.instance) - set(expected))[0]
        return f"{where} has unknown key {unknown!r}; expected keys {expected}"
    if error.validator == "required":
        missing = next(key for key in error.validator_value if key not in error.instance)
        return f"{where} is missing key {missing!r}"
    schemas = [_validator().schema]  # the schema of each key along the path
    for key in path:
        schemas.append(schemas[-1]["properties"][key] if isinstance(key, str) else schemas[-1]["items"])
    depth = max(i for i, schema in enumerate(schemas) if "description" in schema)
    value = data
    for key in path[:depth]:
        value = value[key]
    where = _where(path[:depth]) or "the top level"
    return f"{where} = {json.dumps(value)}: expected {schemas[depth]['description']}"


def _not_a_number(constant: str) -> float:
    """json.loads's hook for NaN and Infinity, which Python accepts but a length cannot be."""
    raise ValueError(f"{constant} is not a number")


def parse_arrangement(data: Any, name: str) -> Arrangement:
    """An Arrangement from decoded JSON, checked against the format's JSON Schema (SCHEMA_PATH) and
    then for what a schema cannot say (a cube's equal sides); ConfigError (without the file name)."""
    fault = _schema_fault(data)
    if fault:
        raise ConfigError(fault)
    objects = data["objects"]
    colors = distinct_colors(len(objects), np.random.default_rng(0))
    parsed = []
    for i, raw in enumerate(objects):
        size = tuple(float(v) for v in raw["size"])
        problem = validate_size(raw["shape"], size)
        if problem:
            raise ConfigError(f"objects[{i}]: {problem}")
        x, y, yaw_deg = (float(v) for v in raw["pose"])
        color = tuple(float(v) for v in raw.get("color", colors[i]))
        parsed.append(ArrangedObject(ObjectSpec(raw["shape"], size, color, raw.get("lying", False)), x, y,
                                     math.radians(yaw_deg)))
    return Arrangement(data.get("name", name), data.get("description", ""), tuple(parsed))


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
        data = json.loads(path.read_text(), parse_constant=_not_a_number)
    except FileNotFoundError:
        raise ConfigError(f"arrangement file {path} does not exist") from None
    except OSError as error:
        raise ConfigError(f"{path}: cannot be read: {error.strerror or error}") from None
    except ValueError as error:  # bad JSON, bad UTF-8, NaN or Infinity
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
