"""Where the open jaws would land: the XEG-32's two open plates projected onto the heightmap.

A grasp descends with the jaws open. If either plate comes down on something (the object itself when
it is wider than the opening along the grasp direction, or a neighbour), a real arm would drive the
plate into it; the twin's contacts would squeeze the object into the table and fling it out. So the
grasp's depth is limited before anything moves: the jaw tips stop above the highest surface the
camera sees under either plate (`jaw_landing_height`), and the grasp then closes on whatever lies
between the plates at that height, or on air.
"""

from __future__ import annotations

import cv2
import numpy as np

from twin.description import JAW_CLOSED_GAP, JAW_PLATE_X, JAW_PLATE_Z, JAW_TRAVEL

OPEN_GAP = JAW_CLOSED_GAP + 2 * JAW_TRAVEL  # 33 mm between the open jaw faces
# A surface counts when it covers this many pixels under the plates (7 mm^2 at 1.34 mm per pixel):
# an object's corner under a plate's edge does, a few noisy depth pixels do not (the fourth-highest
# height under the plates over bare table with the D415 noise model stays below 3 mm).
LANDING_MIN_PIXELS = 4
# The plates are looked at this much larger than they are: a heightmap pixel is 1.34 mm, and an
# object's edge seen by the camera can sit a pixel inside its true side.
LANDING_MARGIN = 0.003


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


def jaw_landing_height(
    depth_hm: np.ndarray, centre: tuple[int, int], phi: float, resolution: float
) -> float:
    """Height (metres above the table, as the heightmap holds it) of the highest surface under the
    open plates of a grasp at `centre` along phi; 0.0 when both plates are over bare table or off
    the map."""
    heights = depth_hm[open_jaw_footprint(depth_hm.shape, centre, phi, resolution, LANDING_MARGIN)]
    if heights.size < LANDING_MIN_PIXELS:
        return 0.0
    return max(0.0, float(np.partition(heights, -LANDING_MIN_PIXELS)[-LANDING_MIN_PIXELS]))
