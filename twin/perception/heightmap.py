"""RGB-D frame -> colour and depth heightmaps over the workspace, and pixel <-> Base conversions.

One function for sim and real: the depth image is back-projected with the pinhole intrinsics,
moved into the Base frame with the camera pose, cropped to the workspace box and binned into a
square grid (row ~ Base y from y_min, col ~ Base x from x_min, see twin/types.py). Where several
points fall into one cell the highest wins (it is what a top-down gripper meets first), and the
colour heightmap takes that point's colour. Pixels with no depth (0, or not finite) are ignored;
cells that no point reached stay 0 in both maps, as in VPG.
"""

from __future__ import annotations

import numpy as np

from twin.errors import TwinError
from twin.types import CameraIntrinsics, Heightmaps, RGBDFrame, Workspace

DEFAULT_RESOLUTION = 0.30 / 224  # metres per pixel of the default cell's heightmaps (224 px over 30 cm)

# Heights are quantised to this step only to order points inside a cell (the stored height is exact).
_ORDER_STEP_M = 5e-5
_ORDER_BITS = 20  # up to 2**20 * 50 um = 52 m of height range: far more than any cell needs
_POINT_BITS = 23  # up to 8 M depth pixels per frame
_MAX_SIZE = 1 << ((63 - _ORDER_BITS - _POINT_BITS) // 2)  # the cell index gets the remaining bits


_RAY_CACHE: dict = {}
_RAY_CACHE_SIZE = 4


def _base_rays(
    intrinsics: CameraIntrinsics, shape: tuple[int, int], pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel ray directions in the Base frame, scaled so that depth 1 m along the optical axis
    is the point: p = camera position + depth * ray. Cached: the camera and its pose rarely change."""
    key = (intrinsics, shape, pose.tobytes())
    rays = _RAY_CACHE.get(key)
    if rays is None:
        h, w = shape
        u = (np.arange(w) - intrinsics.cx) / intrinsics.fx
        v = (np.arange(h) - intrinsics.cy) / intrinsics.fy
        optical = np.stack([*np.meshgrid(u, v), np.ones(shape)], axis=-1).reshape(-1, 3)
        base = (optical @ pose[:3, :3].T).astype(np.float32)
        rays = tuple(np.ascontiguousarray(base[:, k]) for k in range(3))
        if len(_RAY_CACHE) >= _RAY_CACHE_SIZE:  # a few cameras/poses at a time, never unbounded
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return rays


def make_heightmaps(
    frame: RGBDFrame, camera_pose: np.ndarray, workspace: Workspace, size: int = 224
) -> Heightmaps:
    """Project `frame` into `size` x `size` heightmaps over `workspace`.

    camera_pose is the 4x4 transform from the camera's optical frame (OpenCV: z forward, x right,
    y down) to the Base frame. Depth heights are metres above workspace.table_z, clipped at 0;
    points above workspace.z_max are dropped (they are not on the table: e.g. a stray arm link).
    """
    depth = np.asarray(frame.depth, dtype=np.float32)
    rgb = np.asarray(frame.rgb)
    if depth.ndim != 2 or rgb.shape[:2] != depth.shape or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise TwinError(f"frame shapes rgb {rgb.shape} / depth {depth.shape}: expected (H, W, 3) and (H, W)")
    pose = np.asarray(camera_pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise TwinError(f"camera_pose shape {pose.shape}: expected a 4x4 transform")
    if not 1 <= size <= _MAX_SIZE:
        raise TwinError(f"heightmap size {size}: expected 1..{_MAX_SIZE} pixels per side")
    if depth.size >= 1 << _POINT_BITS:
        raise TwinError(f"depth image {depth.shape}: expected fewer than {1 << _POINT_BITS} pixels")

    ray_x, ray_y, ray_z = _base_rays(frame.intrinsics, depth.shape, pose)
    z = depth.ravel()
    origin = pose[:3, 3].astype(np.float32)
    scale_x = np.float32(size / (workspace.x_max - workspace.x_min))
    scale_y = np.float32(size / (workspace.y_max - workspace.y_min))
    # cell coordinates straight from the rays: col = (origin_x + z * ray_x - x_min) * scale
    col_f = ray_x * z
    col_f += origin[0] - np.float32(workspace.x_min)
    col_f *= scale_x
    row_f = ray_y * z
    row_f += origin[1] - np.float32(workspace.y_min)
    row_f *= scale_y
    pz = ray_z * z
    pz += origin[2]
    # no depth (0) is not a point; NaN compares False everywhere, +inf lands outside the box
    inside = np.flatnonzero(
        (z > 0)
        & (col_f >= 0)
        & (col_f < size)
        & (row_f >= 0)
        & (row_f < size)
        & (pz <= np.float32(workspace.z_max))
    )
    cell = row_f[inside].astype(np.int64) * size + col_f[inside].astype(np.int64)
    height = np.maximum(pz[inside] - np.float32(workspace.table_z), 0.0)
    source = inside

    depth_hm = np.zeros(size * size, dtype=np.float32)
    color_hm = np.zeros((size * size, 3), dtype=np.uint8)
    if cell.size:
        # One int64 sort key (cell, quantised height, source pixel): the last entry of each cell
        # group is its highest point. A single np.sort is several times faster than lexsort.
        order = np.minimum(height / _ORDER_STEP_M, (1 << _ORDER_BITS) - 1).astype(np.int64)
        point = np.arange(cell.size, dtype=np.int64)
        key = (cell << (_ORDER_BITS + _POINT_BITS)) | (order << _POINT_BITS) | point
        key.sort()
        cells = key >> (_ORDER_BITS + _POINT_BITS)
        last = np.flatnonzero(np.append(cells[1:] != cells[:-1], True))
        winner = key[last] & ((1 << _POINT_BITS) - 1)
        depth_hm[cells[last]] = height[winner]
        color_hm[cells[last]] = rgb.reshape(-1, 3)[source[winner]]
    return Heightmaps(
        color=color_hm.reshape(size, size, 3), depth=depth_hm.reshape(size, size), workspace=workspace
    )


def pixel_to_base(row: int, col: int, heightmaps: Heightmaps) -> tuple[float, float, float]:
    """Base-frame point at the centre of heightmap cell (row, col); z is the table plus its height."""
    size_y, size_x = heightmaps.depth.shape
    if not (0 <= row < size_y and 0 <= col < size_x):
        raise TwinError(f"heightmap pixel ({row}, {col}): expected 0 <= row < {size_y}, 0 <= col < {size_x}")
    ws = heightmaps.workspace
    x = ws.x_min + (col + 0.5) * (ws.x_max - ws.x_min) / size_x
    y = ws.y_min + (row + 0.5) * (ws.y_max - ws.y_min) / size_y
    return float(x), float(y), float(ws.table_z + heightmaps.depth[row, col])


def base_to_pixel(x: float, y: float, workspace: Workspace, size: int = 224) -> tuple[int, int]:
    """Heightmap cell (row, col) holding Base point (x, y); the inverse of pixel_to_base."""
    if not workspace.contains_xy(x, y):
        raise TwinError(
            f"point ({x:.4f}, {y:.4f}) m is outside the workspace "
            f"x [{workspace.x_min}, {workspace.x_max}], y [{workspace.y_min}, {workspace.y_max}]"
        )
    col = int((x - workspace.x_min) * size / (workspace.x_max - workspace.x_min))
    row = int((y - workspace.y_min) * size / (workspace.y_max - workspace.y_min))
    return min(row, size - 1), min(col, size - 1)
