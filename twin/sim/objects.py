"""The five toy-block shapes of the paper's cell, sized for the XEG-32 and added to a MuJoCo spec.

Every object is one free body whose frame sits at the centre of its bounding box, with the body's
z axis up when the object rests on its base. `ObjectSpec.extents` is that bounding box (x, y, z
full lengths, metres) in the body frame:

- cube: edge x edge x edge.
- cuboid: length (x) x width (y) x height (z); the width is the graspable side.
- cylinder: diameter x diameter x height, axis along z; `lying=True` turns the axis to body x, so it
  rests on its curved side and rolls (extents become height x diameter x diameter).
- prism: a triangular prism, base width (x) x length (y) x height (z), the triangle in the xz-plane;
  grasped across its length, between the two parallel triangular faces.
- arch: a bridge of three boxes (two legs and a beam), length (x) x depth (y) x height (z), the gap
  under the beam along x; grasped across its depth.

MuJoCo collides convex shapes only, so the prism is a convex mesh and the arch several boxes.
Masses follow from a wood density (beech/pine toy blocks, ~700 kg/m^3); friction is wood on wood.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

Shape = Literal["cube", "cuboid", "cylinder", "prism", "arch"]
SHAPES: tuple[Shape, ...] = ("cube", "cuboid", "cylinder", "prism", "arch")

GRIPPER_OPENING = 0.033  # XEG-32 jaw gap fully open, metres
MAX_GRASP_WIDTH = 0.028  # widest graspable side we generate: 5 mm of clearance to the open jaws
WOOD_DENSITY = 700.0  # kg/m^3
# MuJoCo friction: sliding (wood on wood ~0.5), torsional and rolling (metres of lever arm). Rolling
# friction is what brings a lying cylinder to rest; condim 6 makes MuJoCo use all three.
OBJECT_FRICTION = (0.5, 0.005, 0.0005)
OBJECT_CONDIM = 6

# Arch proportions: each leg is this fraction of the length, the beam this fraction of the height.
ARCH_LEG_FRACTION = 0.3
ARCH_BEAM_FRACTION = 0.4

# Ranges (metres) that random objects are drawn from, as (x, y, z) extents before `lying`.
# Each keeps one horizontal side within 20..28 mm so it fits the gripper's 33 mm opening.
SIZE_RANGES: dict[Shape, tuple[tuple[float, float], ...]] = {
    "cube": ((0.022, 0.028),),  # edge
    "cuboid": ((0.040, 0.050), (0.020, 0.028), (0.020, 0.028)),
    "cylinder": ((0.022, 0.028), (0.030, 0.045)),  # diameter, height
    "prism": ((0.030, 0.040), (0.020, 0.028), (0.022, 0.030)),
    "arch": ((0.045, 0.055), (0.020, 0.028), (0.024, 0.030)),
}


@dataclass(frozen=True)
class ObjectSpec:
    """One object's shape, its extents (x, y, z in metres, see the module docstring), colour (RGB
    0..1) and, for cylinders, whether it lies on its side."""

    shape: Shape
    size: tuple[float, float, float]
    color: tuple[float, float, float]
    lying: bool = False

    @property
    def extents(self) -> tuple[float, float, float]:
        """Bounding box in the body frame (z up when resting)."""
        sx, sy, sz = self.size
        if self.shape == "cylinder" and self.lying:
            return (sz, sx, sx)
        return (sx, sy, sz)

    @property
    def grasp_width(self) -> float:
        """The width across the side the gripper should close on (parallel faces or the round)."""
        ex, ey, _ = self.extents
        if self.shape == "cube":
            return ex
        if self.shape == "cylinder":
            return self.size[0]
        if self.shape == "cuboid":
            return min(ex, ey)
        return ey  # prism, arch: across y (parallel faces)

    def fits_gripper(self, clearance: float = 0.003) -> bool:
        """True when the graspable side passes the open jaws with `clearance` to spare."""
        return self.grasp_width <= GRIPPER_OPENING - clearance


def validate_size(shape: str, size: tuple[float, ...]) -> str | None:
    """Why a (shape, size) pair is not a valid object, or None when it is."""
    if shape not in SHAPES:
        return f"shape {shape!r} is not one of {list(SHAPES)}"
    if len(size) != 3 or any(not np.isfinite(s) or s <= 0.0 or s > 0.2 for s in size):
        return f"size {list(size)!r} must be three lengths in metres, each in (0, 0.2]"
    if shape == "cube" and not (size[0] == size[1] == size[2]):
        return f"a cube's size {list(size)!r} must have three equal sides"
    if shape == "cylinder" and size[0] != size[1]:
        return f"a cylinder's size {list(size)!r} must be [diameter, diameter, height]"
    return None


def distinct_colors(count: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """Saturated colours with hues spread evenly (random offset and order), so that colour alone
    separates touching objects and none looks like the grey table. Neighbouring hues alternate
    between a vivid and a softer tone, so that they differ in brightness too."""
    offset = rng.uniform(0.0, 1.0)
    colors = []
    for i in range(count):
        hue = (offset + i / max(count, 1)) % 1.0
        vivid = i % 2 == 0
        saturation = rng.uniform(0.9, 1.0) if vivid else rng.uniform(0.7, 0.8)
        value = rng.uniform(0.92, 1.0) if vivid else rng.uniform(0.75, 0.85)
        colors.append(tuple(float(c) for c in colorsys.hsv_to_rgb(hue, saturation, value)))
    order = rng.permutation(count)
    return [colors[i] for i in order]


def random_object(
    shape: Shape, rng: np.random.Generator, color: tuple[float, float, float], lying_prob: float = 0.3
) -> ObjectSpec:
    """An object of `shape` with extents drawn from SIZE_RANGES."""
    draws = [float(rng.uniform(lo, hi)) for lo, hi in SIZE_RANGES[shape]]
    if shape == "cube":
        size = (draws[0],) * 3
    elif shape == "cylinder":
        size = (draws[0], draws[0], draws[1])
    else:
        size = tuple(draws)
    lying = shape == "cylinder" and bool(rng.uniform() < lying_prob)
    return ObjectSpec(shape, size, color, lying)


def random_objects(
    count: int,
    rng: np.random.Generator,
    shape_weights: dict[Shape, float] | None = None,
    lying_prob: float = 0.3,
) -> list[ObjectSpec]:
    """`count` random objects: shapes drawn with `shape_weights` (uniform by default)."""
    weights = np.array([(shape_weights or {}).get(s, 1.0) for s in SHAPES], dtype=float)
    shapes = rng.choice(len(SHAPES), size=count, p=weights / weights.sum())
    colors = distinct_colors(count, rng)
    return [random_object(SHAPES[k], rng, colors[i], lying_prob) for i, k in enumerate(shapes)]


def _prism_vertices(sx: float, sy: float, sz: float) -> list[float]:
    """Six corners of a triangular prism centred in its bounding box (triangle in the xz-plane)."""
    corners = []
    for y in (-sy / 2, sy / 2):
        corners += [(-sx / 2, y, -sz / 2), (sx / 2, y, -sz / 2), (0.0, y, sz / 2)]
    return [c for corner in corners for c in corner]


def add_object(
    spec: mujoco.MjSpec, name: str, obj: ObjectSpec, pos: np.ndarray, quat: np.ndarray
) -> mujoco.MjsBody:
    """Add `obj` as a free body `name` at pos/quat (world frame); its geoms are `name/<part>`."""
    body = spec.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}/free")
    rgba = [*obj.color, 1.0]
    common = dict(
        rgba=rgba, density=WOOD_DENSITY, friction=list(OBJECT_FRICTION), condim=OBJECT_CONDIM, group=0
    )
    sx, sy, sz = obj.size
    if obj.shape in ("cube", "cuboid"):
        body.add_geom(name=f"{name}/box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, sz / 2],
                      **common)
    elif obj.shape == "cylinder":
        # Lying: rotate the cylinder's z axis onto body x (a quarter turn about y).
        quat_geom = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0] if obj.lying else [1.0, 0.0, 0.0, 0.0]
        body.add_geom(name=f"{name}/cylinder", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[sx / 2, sz / 2, 0],
                      quat=quat_geom, **common)
    elif obj.shape == "prism":
        mesh = spec.add_mesh(name=f"{name}/mesh")
        mesh.uservert = _prism_vertices(sx, sy, sz)
        body.add_geom(name=f"{name}/prism", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, **common)
    elif obj.shape == "arch":
        leg = ARCH_LEG_FRACTION * sx
        beam = ARCH_BEAM_FRACTION * sz
        for side, label in ((-1, "leg_a"), (1, "leg_b")):
            body.add_geom(name=f"{name}/{label}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=[leg / 2, sy / 2, (sz - beam) / 2],
                          pos=[side * (sx - leg) / 2, 0.0, -beam / 2], **common)
        body.add_geom(name=f"{name}/beam", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, beam / 2],
                      pos=[0.0, 0.0, (sz - beam) / 2], **common)
    else:
        raise ValueError(f"unknown shape {obj.shape!r}")
    return body
