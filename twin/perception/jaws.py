"""Where the open jaws would land: the XEG-32's two open plates projected onto the heightmap.

A grasp descends with the jaws open. If either plate comes down on something (the object itself when
it is wider than the opening along the grasp direction, or a neighbour), a real arm would drive the
plate into it; the twin's contacts would squeeze the object into the table and fling it out. So the
grasp's depth is limited before anything moves: the jaw tips stop above the highest surface the
camera sees under either plate (`jaw_landing_height`), and the grasp then closes on whatever lies
between the plates at that height, or on air.

Past the heightmap's border the camera sees nothing, and the twin's table goes on. An object
straddling the workspace's edge shows only its inner part: a plate beyond the border may come down
on the unseen rest and push it out of the workspace (replayed evaluation trials). So the choice of
rotations (`clear_grasp_rotations`) prefers, per pixel, those still clear when what lies on the
border is taken to go on past it; only where none is, it falls back to a bare table past the border
(reading the outside as blocked everywhere had forbidden every grasp near the edge, and lowered
completion). The planner's landing height reads the outside as bare table.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import cv2
import numpy as np

from twin.description import JAW_CLOSED_GAP, JAW_PLATE_X, JAW_PLATE_Z, JAW_TIP_BEYOND_TCP, JAW_TRAVEL

OPEN_GAP = JAW_CLOSED_GAP + 2 * JAW_TRAVEL  # 33 mm between the open jaw faces
# A surface counts when it covers this many pixels under the plates (7 mm^2 at 1.34 mm per pixel):
# an object's corner under a plate's edge does, a few noisy depth pixels do not (the fourth-highest
# height under the plates over bare table with the D415 noise model stays below 3 mm).
LANDING_MIN_PIXELS = 4
# The plates are looked at this much larger than they are: a heightmap pixel is 1.34 mm, and an
# object's edge seen by the camera can sit a pixel inside its true side.
LANDING_MARGIN = 0.003
LANDING_CLEARANCE = 0.003  # m between the open jaw tips and what they would land on


def open_jaw_footprint(
    shape: tuple[int, int], centre: tuple[int, int], phi: float, resolution: float, margin: float = 0.0
) -> np.ndarray:
    """bool mask of the two open jaw plates around `centre` (row, col) closing along phi (col ~ x,
    row ~ y), each grown by `margin` metres outwards and sideways (never into the gap between them,
    where the object to grasp is); the part beyond the heightmap is left out (it is bare table)."""
    mask = np.zeros(shape, np.uint8)
    along = np.array([np.cos(phi), np.sin(phi)])
    across = np.array([-along[1], along[0]])
    inner, outer = OPEN_GAP / 2, OPEN_GAP / 2 + JAW_PLATE_X + margin
    half_width = JAW_PLATE_Z / 2 + margin
    c = np.array([centre[1], centre[0]], dtype=float)
    for sign in (1.0, -1.0):
        offsets = ((inner, -half_width), (outer, -half_width), (outer, half_width), (inner, half_width))
        corners = [c + (sign * d * along + w * across) / resolution for d, w in offsets]
        cv2.fillConvexPoly(mask, np.round(np.array(corners)).astype(np.int32), 1)
    return mask.astype(bool)


@functools.lru_cache(maxsize=64)
def _plate_kernel(phi: float, resolution: float) -> np.ndarray:
    """The plates' footprint, grown by LANDING_MARGIN, on a small square centred on the tcp pixel:
    the same for every pixel, so it is made once per angle."""
    radius = int(np.ceil(np.hypot(OPEN_GAP / 2 + JAW_PLATE_X, JAW_PLATE_Z / 2) / resolution
                         + LANDING_MARGIN * 2 / resolution)) + 1
    size = 2 * radius + 1
    return open_jaw_footprint((size, size), (radius, radius), phi, resolution, LANDING_MARGIN)


def _landing_heights(padded: np.ndarray, radius: int, pixels: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The LANDING_MIN_PIXELS-th highest height under `kernel` at each (row, col) of `pixels`, read
    from the heightmap padded by `radius` with bare table."""
    rows, cols = np.nonzero(kernel)
    heights = padded[pixels[:, :1] + rows[None], pixels[:, 1:] + cols[None]]  # (N, kernel pixels)
    return np.maximum(np.partition(heights, -LANDING_MIN_PIXELS, axis=1)[:, -LANDING_MIN_PIXELS], 0.0)


def jaw_landing_height(
    depth_hm: np.ndarray, centre: tuple[int, int], phi: float, resolution: float
) -> float:
    """Height (metres above the table, as the heightmap holds it) of the highest surface under the
    open plates of a grasp at `centre` along phi; 0.0 when both plates are over bare table or off
    the map."""
    kernel = _plate_kernel(float(phi), float(resolution))
    radius = kernel.shape[0] // 2
    padded = np.pad(depth_hm, radius)
    return float(_landing_heights(padded, radius, np.array([centre]), kernel)[0])


def tcp_floor_height(landing_height: float | np.ndarray) -> float | np.ndarray:
    """The lowest tcp height (above the table) that keeps the open jaw tips LANDING_CLEARANCE above a
    surface `landing_height` high."""
    return landing_height + JAW_TIP_BEYOND_TCP + LANDING_CLEARANCE


def clear_grasp_rotations(
    depth_hm: np.ndarray,
    allowed: np.ndarray,
    num_rotations: int,
    resolution: float,
    tcp_height: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray:
    """(R, H, W) bool: the grasps at `allowed` pixels whose open jaws reach the depth the planner
    would take them to, `tcp_height(surface height)` above the table, without landing on anything.
    Exploration and the greedy choice then try only grasps that can close around their object; at a
    pixel near the border, only those whose plates stay clear of what the border cuts, if any is."""
    clear = np.zeros((num_rotations, *depth_hm.shape), dtype=bool)
    pixels = np.argwhere(allowed)
    if not len(pixels):
        return clear
    reach = tcp_height(depth_hm[pixels[:, 0], pixels[:, 1]])
    radius = _plate_kernel(0.0, float(resolution)).shape[0] // 2  # the same for every angle
    bare_past_border, cut_goes_on = np.pad(depth_hm, radius), np.pad(depth_hm, radius, mode="edge")
    loose = np.zeros((num_rotations, len(pixels)), dtype=bool)
    strict = np.zeros_like(loose)
    for k in range(num_rotations):
        kernel = _plate_kernel(2 * np.pi * k / num_rotations, float(resolution))
        for tier, padded in ((loose, bare_past_border), (strict, cut_goes_on)):
            tier[k] = tcp_floor_height(_landing_heights(padded, radius, pixels, kernel)) <= reach + 1e-9
    clear[:, pixels[:, 0], pixels[:, 1]] = np.where(strict.any(axis=0), strict, loose)
    return clear
