"""Did an action change the scene? VPG's push-success rule on depth heightmaps.

VPG counts heightmap pixels whose height changed by more than 1 cm (and at most 30 cm: larger
jumps are sensor glitches or the arm) and calls a push successful above 300 such pixels. VPG's
heightmaps are 2 mm per pixel; ours are 224 px over 30 cm = 1.34 mm per pixel. We keep the count of
300 at our default resolution on purpose: 300 px is 5.4 cm^2 here (VPG's 300 px are 12 cm^2), but
our objects are 2-3 cm across instead of VPG's 5 cm blocks, so 300 px is still between half and
all of one object's top face: a 2.5 cm object moved by about 1.1 cm (2 x 2.5 x 1.1 cm^2 changes).
`push_change_threshold` scales the count by area for any other resolution, so the rule stays
5.4 cm^2 whatever the heightmap size.
"""

from __future__ import annotations

import numpy as np

from twin.errors import TwinError
from twin.perception.heightmap import DEFAULT_RESOLUTION

PUSH_CHANGE_PIXELS = 300  # at DEFAULT_RESOLUTION


def changed_pixels(
    before_depth_hm: np.ndarray, after_depth_hm: np.ndarray, threshold: float = 0.01, max_change: float = 0.3
) -> int:
    """Number of cells whose height changed by more than `threshold` and at most `max_change` metres."""
    before = np.asarray(before_depth_hm, dtype=np.float32)
    after = np.asarray(after_depth_hm, dtype=np.float32)
    if before.shape != after.shape:
        raise TwinError(f"heightmap shapes {before.shape} and {after.shape} differ: expected the same shape")
    diff = np.abs(after - before)  # NaN compares False below, so it never counts as a change
    return int(np.count_nonzero((diff > threshold) & (diff <= max_change)))


def push_change_threshold(resolution: float) -> int:
    """PUSH_CHANGE_PIXELS scaled to heightmaps of `resolution` metres per pixel (same area)."""
    if not resolution > 0:
        raise TwinError(f"heightmap resolution {resolution}: expected a positive number of metres per pixel")
    return max(1, round(PUSH_CHANGE_PIXELS * (DEFAULT_RESOLUTION / resolution) ** 2))


def scene_changed(before_depth_hm: np.ndarray, after_depth_hm: np.ndarray, resolution: float) -> bool:
    """VPG's push-success test: more changed cells than the threshold for this resolution."""
    return changed_pixels(before_depth_hm, after_depth_hm) > push_change_threshold(resolution)
