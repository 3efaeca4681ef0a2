"""Triangle meshes of a compiled MuJoCo model's geoms, grouped by body, for the viewers.

The viewers draw the twin's own model (so what you see is what is simulated): every visible geom
becomes a mesh in its body's frame, and a viewer only moves the body frames afterwards. Primitive
shapes are tessellated with trimesh; mesh geoms use the model's own vertex and face arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

# MuJoCo's own viewer shows groups 0-2 by default; the robot puts its collision geoms in group 3.
VISIBLE_GROUPS = (0, 1, 2)
PLANE_HALF_SIZE = 1.0  # metres, for infinite planes (size 0)


@dataclass(frozen=True)
class GeomMesh:
    """One geom as a triangle mesh in its body's frame."""

    name: str
    body_id: int
    vertices: np.ndarray  # (V, 3) float32, in the geom frame
    faces: np.ndarray  # (F, 3) uint32
    rgba: tuple[float, float, float, float]
    position: np.ndarray  # (3,) geom frame in the body frame
    wxyz: np.ndarray  # (4,)


def _primitive_mesh(geom_type: int, size: np.ndarray) -> trimesh.Trimesh | None:
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size)
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[16, 16])
    if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    if geom_type == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        sphere.apply_scale(size)
        return sphere
    if geom_type == mujoco.mjtGeom.mjGEOM_PLANE:
        half = [s if s > 0 else PLANE_HALF_SIZE for s in size[:2]]
        plane = trimesh.creation.box(extents=[2 * half[0], 2 * half[1], 1e-3])
        plane.apply_translation([0.0, 0.0, -5e-4])  # its top face is the plane
        return plane
    return None


def _geom_rgba(model: mujoco.MjModel, geom_id: int) -> tuple[float, float, float, float]:
    material = model.geom_matid[geom_id]
    rgba = model.mat_rgba[material] if material >= 0 else model.geom_rgba[geom_id]
    return tuple(float(c) for c in rgba)


def geom_mesh(model: mujoco.MjModel, geom_id: int) -> GeomMesh | None:
    """The mesh of one geom, or None for geom types that cannot be drawn (height fields, SDFs)."""
    geom_type = int(model.geom_type[geom_id])
    if geom_type == mujoco.mjtGeom.mjGEOM_MESH:
        mesh_id = model.geom_dataid[geom_id]
        v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
        f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
        vertices = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float32)
        faces = np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.uint32)
    else:
        shape = _primitive_mesh(geom_type, np.asarray(model.geom_size[geom_id], dtype=float))
        if shape is None:
            return None
        vertices = np.asarray(shape.vertices, dtype=np.float32)
        faces = np.asarray(shape.faces, dtype=np.uint32)
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom_id) or f"geom_{geom_id}"
    return GeomMesh(
        name=name,
        body_id=int(model.geom_bodyid[geom_id]),
        vertices=vertices,
        faces=faces,
        rgba=_geom_rgba(model, geom_id),
        position=np.array(model.geom_pos[geom_id], dtype=float),
        wxyz=np.array(model.geom_quat[geom_id], dtype=float),
    )


def visible_geom_meshes(
    model: mujoco.MjModel, bodies: set[int] | None = None, groups: tuple[int, ...] = VISIBLE_GROUPS
) -> list[GeomMesh]:
    """Meshes of the geoms in `groups` (and in `bodies`, when given) that are not fully transparent."""
    meshes = []
    for geom_id in range(model.ngeom):
        if model.geom_group[geom_id] not in groups:
            continue
        if bodies is not None and int(model.geom_bodyid[geom_id]) not in bodies:
            continue
        mesh = geom_mesh(model, geom_id)
        if mesh is not None and mesh.rgba[3] > 0.0:
            meshes.append(mesh)
    return meshes


def subtree_bodies(model: mujoco.MjModel, root: int) -> set[int]:
    """Ids of `root` and every body below it in the kinematic tree."""
    bodies = {root}
    for body in range(root + 1, model.nbody):  # MuJoCo orders bodies so parents come first
        if int(model.body_parentid[body]) in bodies:
            bodies.add(body)
    return bodies


def find_by_suffix(model: mujoco.MjModel, obj: mujoco.mjtObj, suffix: str) -> int:
    """Id of the one object named `suffix` or ending in `suffix` after a prefix (attached models
    get prefixed names, e.g. `robot/joint_1`); -1 when there is none."""
    exact = mujoco.mj_name2id(model, obj, suffix)
    if exact >= 0:
        return exact
    count = {
        mujoco.mjtObj.mjOBJ_BODY: model.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
        mujoco.mjtObj.mjOBJ_SITE: model.nsite,
        mujoco.mjtObj.mjOBJ_GEOM: model.ngeom,
        mujoco.mjtObj.mjOBJ_CAMERA: model.ncam,
    }[obj]
    matches = []
    for index in range(count):
        name = mujoco.mj_id2name(model, obj, index) or ""
        if len(name) > len(suffix) and name.endswith(suffix) and name[-len(suffix) - 1] in "/_:":
            matches.append((len(name), index))
    return min(matches)[1] if matches else -1


@dataclass(frozen=True)
class BodyMesh:
    """All visible geoms of one body merged into one mesh in the body frame (fewer entities)."""

    body_id: int
    vertices: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) uint32
    vertex_colors: np.ndarray  # (V, 4) uint8


def merged_body_meshes(model: mujoco.MjModel, bodies: set[int] | None = None) -> dict[int, BodyMesh]:
    """Body id -> its visible geoms merged into one mesh expressed in the body's frame."""
    parts: dict[int, list[GeomMesh]] = {}
    for mesh in visible_geom_meshes(model, bodies):
        parts.setdefault(mesh.body_id, []).append(mesh)
    merged = {}
    for body, meshes in parts.items():
        vertices, faces, colors, offset = [], [], [], 0
        for mesh in meshes:
            rotation = np.empty(9)
            mujoco.mju_quat2Mat(rotation, mesh.wxyz)
            vertices.append(mesh.vertices @ rotation.reshape(3, 3).T.astype(np.float32) + mesh.position)
            faces.append(mesh.faces + offset)
            rgba = np.clip(np.round(np.asarray(mesh.rgba) * 255), 0, 255).astype(np.uint8)
            colors.append(np.broadcast_to(rgba, (mesh.vertices.shape[0], 4)))
            offset += mesh.vertices.shape[0]
        merged[body] = BodyMesh(
            body_id=body,
            vertices=np.concatenate(vertices).astype(np.float32),
            faces=np.concatenate(faces).astype(np.uint32),
            vertex_colors=np.concatenate(colors),
        )
    return merged
