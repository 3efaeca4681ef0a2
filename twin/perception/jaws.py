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
LANDING_PERCENTILE = 97.0  # of the heights under the plates: robust to a few noisy depth pixels


def open_jaw_footprint(
    shape: tuple[int, int], centre: tuple[int, int], phi: float, resolution: float
) -> np.ndarray:
    """bool mask of the two open jaw plates around `centre` (row, col) closing along phi (col ~ x,
    row ~ y); the part beyond the heightmap is left out (it is bare table)."""
    mask = np.zeros(shape, np.uint8)
    along = np.array([np.cos(phi), np.sin(phi)])
    across = np.array([-along[1], along[0]])
    inner, outer = OPEN_GAP / 2, OPEN_GAP / 2 + JAW_PLATE_X
    half_width = JAW_PLATE_Z / 2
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
    footprint = open_jaw_footprint(depth_hm.shape, centre, phi, resolution)
    if not footprint.any():
        return 0.0
    return max(0.0, float(np.percentile(depth_hm[footprint], LANDING_PERCENTILE)))
