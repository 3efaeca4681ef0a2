"""Image masks on heightmaps: where the policy may grasp and where it may start a push.

The paper's (Huang et al. 2024) contribution: restrict the Q-maps to pixels where an action can
work. Kinds (the same names for both primitives, so callers pass one setting):
- "none": every pixel (VPG).
- "binary": the object pixels, anything above the table (the paper's "normal binary mask").
- "centre": grasps only at one pixel per object, its centroid; pushes only from a ring around the
  objects (see `push_mask` for the radii).
- "centre-on-object": as "centre", but a centroid that does not lie well on its object (an arch or a
  C-shape: the centroid falls in the gap) is moved onto it, see `object_centres`.

Objects are found in the depth heightmap (pixels above `min_height`), and told apart where they
touch by height steps, by colour (chromaticity, so the shading of one object's faces does not split
it) and by shape (distance-transform peaks), then a watershed assigns every object pixel to one
object. Two touching objects of the same colour and height whose union is convex (two cubes face to
face) stay one object: nothing in a top-down heightmap separates them.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from twin.description import JAW_CLOSED_GAP, JAW_PLATE_X, JAW_PLATE_Z
from twin.errors import TwinError
from twin.perception.heightmap import DEFAULT_RESOLUTION

MaskKind = Literal["none", "binary", "centre", "centre-on-object"]
MASK_KINDS: tuple[str, ...] = ("none", "binary", "centre", "centre-on-object")
CentreMethod = Literal["centroid", "on-object"]

# A pixel is an object pixel above this height: 6x the D415's depth noise RMS at 0.6 m (0.85 mm).
MIN_OBJECT_HEIGHT = 0.005
# The bare table may sit up to this much above its configured height (see table_level).
MAX_TABLE_OFFSET = 0.015
# Fewer connected object pixels than this are noise, not an object (45 px = 0.8 cm^2 at 1.34 mm/px;
# the smallest object's top face is about 1.5 x 1.5 cm = 125 px).
MIN_OBJECT_PX = 45
# A step in height between neighbouring pixels larger than this separates two objects; a sloped
# face (a lying prism or cylinder, up to ~75 deg) changes less than this across the 3x3 gradient.
DEPTH_EDGE_M = 0.010
# A change in chromaticity (r, g, b divided by their sum) larger than this separates two objects,
# plus a margin for camera noise: a pixel of brightness S = r + g + b has chromaticity noise of about
# COLOUR_NOISE / S, so dark pixels need a larger change (below ~100 colour hardly counts).
CHROMA_EDGE = 0.06
COLOUR_NOISE = 4.0  # RMS per 8-bit channel assumed for a real camera (the sim renders none)
NOISE_MARGIN = 3.0
# A distance-transform peak is an object's core when it reaches this fraction of its region's maximum.
CORE_FRACTION = 0.5

# An edge-free part of an object seeds an object only if it is wider than this (2 * 2 px = 5 mm).
MIN_CORE_DIST_PX = 2.0

# The XEG-32's jaws (twin.description, from HIWIN's hiwin_xeg_32_support): plates 27.5 mm along the
# closing axis and 19 mm across it, 1 mm apart when closed. The closed pair is a 56 x 19 mm block.
JAW_PLATE_ALONG = JAW_PLATE_X
JAW_PLATE_ACROSS = JAW_PLATE_Z
CLOSED_JAWS_LENGTH = 2 * JAW_PLATE_ALONG + JAW_CLOSED_GAP
PUSH_CLEARANCE = 0.002  # extra room so the descending jaws miss an object's edge and the noise


def closed_jaws_radius(clearance: float = PUSH_CLEARANCE) -> float:
    """Metres from the tool centre to the farthest point of the closed jaws, plus clearance."""
    return float(np.hypot(CLOSED_JAWS_LENGTH / 2, JAW_PLATE_ACROSS / 2) + clearance)


def default_push_radii(resolution: float = DEFAULT_RESOLUTION) -> tuple[int, int]:
    """(inner, outer) ring radii in pixels for the closed XEG-32 at `resolution` metres per pixel.

    inner = ceil((half-diagonal of the 56 x 19 mm closed jaws = 29.6 mm) + 2 mm clearance), i.e.
    24 px at 1.34 mm/px: from any ring pixel the closed jaws descend beside every object at every one
    of the 16 rotations, never onto one (on the real arm that would be a collision).
    outer = inner + the jaws' 19 mm face width (15 px), i.e. 39 px = 52 mm: a 5 cm push from the
    ring's outer edge towards the nearest object (the jaws' leading face 24 mm from it) still moves
    it by about 2.5 cm.
    """
    inner = int(np.ceil(closed_jaws_radius() / resolution))
    return inner, inner + int(np.ceil(JAW_PLATE_ACROSS / resolution))


def _check_depth(depth_hm: np.ndarray) -> np.ndarray:
    depth = np.asarray(depth_hm, dtype=np.float32)
    if depth.ndim != 2:
        raise TwinError(f"depth heightmap shape {depth.shape}: expected (H, W)")
    return np.fmax(depth, np.float32(0.0))  # NaN (no depth) and below-table values -> 0


def _check_kind(kind: str) -> None:
    if kind not in MASK_KINDS:
        raise TwinError(f"mask kind {kind!r}: expected one of {', '.join(MASK_KINDS)}")


def table_level(depth_hm: np.ndarray) -> float:
    """Height of the bare table in the heightmap (metres, 0 when it is where the config says):
    the median cell, since objects cover far less than half of the workspace. Capped at
    MAX_TABLE_OFFSET: beyond that the map is not of a mostly bare table."""
    return float(min(max(np.median(_check_depth(depth_hm)), 0.0), MAX_TABLE_OFFSET))


def object_mask(
    depth_hm: np.ndarray, min_height: float = MIN_OBJECT_HEIGHT, min_area_px: int = MIN_OBJECT_PX
) -> np.ndarray:
    """bool (H, W): pixels of objects standing more than `min_height` above the table.

    The table is where `table_level` finds it, so a real table a few mm above its configured height
    (a mat, a calibration offset) does not turn into one big object. Single-cell holes (no depth)
    inside an object are closed and specks smaller than `min_area_px` (noise, a stray point) dropped.
    """
    depth = _check_depth(depth_hm)
    above = (depth > table_level(depth) + min_height).astype(np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    above = cv2.morphologyEx(above, cv2.MORPH_CLOSE, kernel)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(above, connectivity=8)
    keep = np.zeros(count, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_px
    return keep[labels]


def _edges(depth: np.ndarray, chroma: np.ndarray | None, brightness: np.ndarray | None) -> np.ndarray:
    """bool (H, W): pixels next to a height step or a change of chromaticity."""
    kernel = np.ones((3, 3), np.uint8)
    edges = cv2.morphologyEx(depth, cv2.MORPH_GRADIENT, kernel) > DEPTH_EDGE_M
    if chroma is not None:
        spread = cv2.morphologyEx(chroma, cv2.MORPH_GRADIENT, kernel)
        spread = np.maximum(np.maximum(spread[..., 0], spread[..., 1]), spread[..., 2])
        local = np.maximum(cv2.blur(brightness, (3, 3)), 1.0)
        edges |= spread > CHROMA_EDGE + NOISE_MARGIN * np.sqrt(2) * COLOUR_NOISE / local
    return edges


def _chromaticity(color_hm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 3) r, g, b over their sum, (H, W) the sum), float32: chromaticity is blind to
    shading. A 3x3 median first takes out single-pixel colour noise."""
    rgb = cv2.medianBlur(np.ascontiguousarray(color_hm, dtype=np.uint8), 3).astype(np.float32)
    total = rgb[..., 0] + rgb[..., 1] + rgb[..., 2]
    return rgb / np.maximum(total, 1.0)[..., None], total


def segment_objects(depth_hm: np.ndarray, color_hm: np.ndarray | None = None) -> np.ndarray:
    """int32 (H, W) labels: 0 background, 1..N one per object (touching objects split, see module doc)."""
    depth = _check_depth(depth_hm)
    if color_hm is not None and np.asarray(color_hm).shape != depth.shape + (3,):
        raise TwinError(f"colour heightmap shape {np.asarray(color_hm).shape}: expected {depth.shape + (3,)}")
    objects = object_mask(depth)
    if not objects.any():
        return np.zeros(depth.shape, np.int32)
    chroma = brightness = None
    if color_hm is not None:
        chroma, brightness = _chromaticity(_fill_empty_cells(np.asarray(color_hm), objects))
    # A 3x3 median drops single-cell holes and noise spikes but keeps the steps between objects.
    interior = (objects & ~_edges(cv2.medianBlur(depth, 3), chroma, brightness)).astype(np.uint8)
    markers = _core_markers(interior, objects)
    # Watershed floods from the markers over an image whose edges are height and colour steps.
    image = np.zeros(depth.shape + (3,), np.uint8)
    image[..., 0] = np.minimum(depth * 2550.0, 255)  # 0.1 m of height -> 255 (depth is >= 0)
    if chroma is not None:
        image[..., 1:] = np.minimum(chroma[..., :2] * 255.0, 255)
    background = markers.max() + 1
    markers[~cv2.dilate(objects.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)] = background
    labels = cv2.watershed(image, markers)
    labels[(labels == background) | (labels < 0) | ~objects] = 0
    return _drop_small(_fill_ridges(labels, objects))


def _fill_empty_cells(color_hm: np.ndarray, objects: np.ndarray) -> np.ndarray:
    """Colour heightmap with the empty (black, no depth point) cells inside objects inpainted from
    their neighbours: a depth dropout on an object must not look like a colour edge."""
    empty = (objects & ((color_hm[..., 0] | color_hm[..., 1] | color_hm[..., 2]) == 0)).astype(np.uint8)
    if not empty.any():
        return color_hm
    return cv2.inpaint(np.ascontiguousarray(color_hm, dtype=np.uint8), empty, 2, cv2.INPAINT_TELEA)


def _fill_ridges(labels: np.ndarray, objects: np.ndarray) -> np.ndarray:
    """Give the object pixels that watershed left on its ridge lines (-1, one pixel wide) the
    label of a neighbour, so an object keeps its whole footprint and its centroid stays exact."""
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(2):
        missing = objects & (labels == 0)
        if not missing.any():
            break
        grown = cv2.dilate(labels.astype(np.uint16), kernel).astype(np.int32)
        labels = np.where(missing, grown, labels)
    return labels


def _core_markers(interior: np.ndarray, objects: np.ndarray) -> np.ndarray:
    """int32 seed labels: the distance-transform cores of the edge-free interior, one per object;
    an object whose interior vanished (all edges) seeds from the whole of itself."""
    dist = cv2.distanceTransform(interior, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    count, parts = cv2.connectedComponents(interior, connectivity=8)
    part_max = np.zeros(count, np.float32)
    inside = interior.ravel() > 0
    np.maximum.at(part_max, parts.ravel()[inside], dist.ravel()[inside])
    # slivers cut off by an edge line (a highlight, a fold) are no object of their own
    wide = part_max >= MIN_CORE_DIST_PX
    core = (interior > 0) & wide[parts] & (dist >= CORE_FRACTION * part_max[parts]) & (dist >= 1.0)
    _, markers = cv2.connectedComponents(core.astype(np.uint8), connectivity=8)
    markers = markers.astype(np.int32)
    n_obj, obj_labels = cv2.connectedComponents(objects.astype(np.uint8), connectivity=8)
    seeded = np.zeros(n_obj, bool)
    seeded[obj_labels[markers > 0]] = True
    unseeded = ~seeded[obj_labels] & objects
    if unseeded.any():
        markers[unseeded] = obj_labels[unseeded] + markers.max()
    return markers


def _drop_small(labels: np.ndarray) -> np.ndarray:
    """Relabel 1..N in order, dropping regions smaller than MIN_OBJECT_PX."""
    sizes = np.bincount(labels.ravel())
    keep = np.flatnonzero(sizes >= MIN_OBJECT_PX)
    keep = keep[keep > 0]
    lut = np.zeros(sizes.size, np.int32)
    lut[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
    return lut[labels]


def object_centres(
    depth_hm: np.ndarray,
    color_hm: np.ndarray | None = None,
    method: CentreMethod = "centroid",
    labels: np.ndarray | None = None,
) -> list[tuple[int, int]]:
    """One (row, col) per object, in label order (labels: `segment_objects`' output, when the
    caller already has it; otherwise it is computed here).

    "centroid": the rounded centroid of the object's pixels (the paper's centre).
    "on-object": the centroid if it lies well inside its object (at least half the object's largest
    distance to its own edge); otherwise the pixel nearest the centroid that does. For convex shapes
    both are the same pixel; for an arch or C-shape lying in the plane the centroid is in the gap
    and this moves it onto the thick part of the object nearest the gap.
    """
    if method not in ("centroid", "on-object"):
        raise TwinError(f"centre method {method!r}: expected 'centroid' or 'on-object'")
    if labels is None:
        labels = segment_objects(depth_hm, color_hm)
    elif np.shape(labels) != np.shape(depth_hm):
        raise TwinError(f"labels shape {np.shape(labels)}: expected the heightmap's {np.shape(depth_hm)}")
    else:
        labels = np.maximum(np.asarray(labels, dtype=np.int64), 0)  # watershed's -1 counts as background
    count = int(labels.max())
    if count == 0:
        return []
    rows, cols = np.indices(labels.shape)
    flat = labels.ravel()
    sizes = np.bincount(flat, minlength=count + 1)[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_row = np.bincount(flat, rows.ravel(), count + 1)[1:] / sizes
        mean_col = np.bincount(flat, cols.ravel(), count + 1)[1:] / sizes
    centres = []
    for label in np.flatnonzero(sizes) + 1:  # given labels may skip numbers
        row, col = mean_row[label - 1], mean_col[label - 1]
        if method == "on-object":
            centres.append(_onto_object(labels == label, row, col))
        else:
            centres.append((int(round(row)), int(round(col))))
    return centres


def _onto_object(region: np.ndarray, row: float, col: float) -> tuple[int, int]:
    x, y, w, h = cv2.boundingRect(region.astype(np.uint8))
    # padded by one pixel: the heightmap border counts as the object's edge
    crop = np.pad(region[y : y + h, x : x + w], 1).astype(np.uint8)
    dist = cv2.distanceTransform(crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    well_inside = dist >= CORE_FRACTION * dist.max()
    r, c = int(round(row)) - y, int(round(col)) - x
    if 0 <= r < h and 0 <= c < w and well_inside[r, c]:
        return r + y, c + x
    cand_r, cand_c = np.nonzero(well_inside)
    best = int(np.argmin((cand_r + y - row) ** 2 + (cand_c + x - col) ** 2))
    return int(cand_r[best]) + y, int(cand_c[best]) + x


def grasp_mask(
    depth_hm: np.ndarray, kind: MaskKind = "centre", color_hm: np.ndarray | None = None
) -> np.ndarray:
    """bool (H, W): pixels where a grasp may be chosen ("centre": one pixel per object)."""
    _check_kind(kind)
    depth = _check_depth(depth_hm)
    if kind == "none":
        return np.ones(depth.shape, bool)
    if kind == "binary":
        return object_mask(depth)
    mask = np.zeros(depth.shape, bool)
    method: CentreMethod = "on-object" if kind == "centre-on-object" else "centroid"
    for r, c in object_centres(depth, color_hm, method):
        mask[r, c] = True
    return mask


def push_mask(
    depth_hm: np.ndarray,
    kind: MaskKind = "centre",
    gripper_px: int | None = None,
    margin_px: int | None = None,
    resolution: float = DEFAULT_RESOLUTION,
) -> np.ndarray:
    """bool (H, W): pixels where a push may start.

    "centre" and "centre-on-object": the ring of pixels farther than `margin_px` from every object
    pixel and within `margin_px + gripper_px` of one: the object region dilated by margin + gripper
    minus the region dilated by the margin alone (computed as one exact Euclidean distance
    transform, the same as dilating with disks). Defaults: `default_push_radii(resolution)`,
    margin 24 px and gripper 15 px at 1.34 mm/px (see there for why).
    """
    _check_kind(kind)
    depth = _check_depth(depth_hm)
    if kind == "none":
        return np.ones(depth.shape, bool)
    objects = object_mask(depth)
    if kind == "binary":
        return objects
    default_inner, default_outer = default_push_radii(resolution)
    inner = default_inner if margin_px is None else margin_px
    width = default_outer - default_inner if gripper_px is None else gripper_px
    if inner < 0 or width < 1:
        raise TwinError(
            f"push ring margin {inner} px, gripper {width} px: expected margin >= 0, gripper >= 1"
        )
    if not objects.any():
        return np.zeros(depth.shape, bool)
    dist = cv2.distanceTransform((~objects).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return (dist > inner) & (dist <= inner + width)


def workspace_is_empty(
    depth_hm: np.ndarray, min_height: float = MIN_OBJECT_HEIGHT, min_area_px: int = MIN_OBJECT_PX
) -> bool:
    """True when no object of at least `min_area_px` pixels stands above `min_height`."""
    return not object_mask(depth_hm, min_height, min_area_px).any()
