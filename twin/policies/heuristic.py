"""A scripted policy so the whole loop runs without learning: grasp the highest graspable object at its
centre, across its narrow side; push when nothing looks graspable.

"Graspable": the object's narrow side fits the open jaws with room to spare, and both open jaws
would land on nothing taller than their tips at the grasp height (so a block pressed against another
is not graspable from that side). A push starts in perception's push ring beside the blocked object
and moves it away from its nearest neighbour, towards the inside of the workspace.
Angles are snapped to the 16 rotation bins the learned policy uses, so the two are comparable.
"""

from __future__ import annotations

import cv2
import numpy as np

from twin.description import JAW_TIP_BEYOND_TCP
from twin.motion import DEFAULT_PARAMS, MotionParams
from twin.perception import object_centres, pixel_to_base, push_mask, segment_objects
from twin.perception.masks import JAW_PLATE_ACROSS, JAW_PLATE_ALONG
from twin.policies import register_policy
from twin.policies.base import Decision
from twin.types import Heightmaps, Outcome, Primitive

ROTATIONS = 16
OPEN_GAP = 0.033  # XEG-32 jaw gap fully open
GRASP_CLEARANCE = 0.002  # per side between an object's narrow side and the open jaws
LANDING_MARGIN = 0.003  # jaw tips must clear whatever is below them by this much
EDGE_MARGIN = 0.03  # a push should leave its object this far inside the workspace


def _bin(phi: float) -> int:
    return int(round(phi / (2 * np.pi / ROTATIONS))) % ROTATIONS


def _bin_angle(k: int) -> float:
    return k * 2 * np.pi / ROTATIONS


def _jaw_footprint(shape: tuple[int, int], centre: tuple[int, int], phi: float, res: float) -> np.ndarray:
    """bool mask of the two open jaw plates around `centre` (row, col) closing along phi."""
    mask = np.zeros(shape, np.uint8)
    along = np.array([np.cos(phi), np.sin(phi)])  # (x ~ col, y ~ row)
    across = np.array([-along[1], along[0]])
    inner, outer = OPEN_GAP / 2, OPEN_GAP / 2 + JAW_PLATE_ALONG
    half_width = JAW_PLATE_ACROSS / 2
    c = np.array([centre[1], centre[0]], dtype=float)
    for sign in (1.0, -1.0):
        offsets = ((inner, -half_width), (outer, -half_width), (outer, half_width), (inner, half_width))
        corners = [c + (sign * d * along + w * across) / res for d, w in offsets]
        cv2.fillConvexPoly(mask, np.round(np.array(corners)).astype(np.int32), 1)
    return mask.astype(bool)


class HeuristicPolicy:
    """Highest graspable object first; otherwise push a blocked object away from its neighbour."""

    def __init__(self, params: MotionParams = DEFAULT_PARAMS) -> None:
        self.params = params

    def decide(self, heightmaps: Heightmaps) -> Decision:
        depth, color = heightmaps.depth, heightmaps.color
        res = heightmaps.resolution
        shape = depth.shape
        labels = segment_objects(depth, color)
        centres = object_centres(depth, color, method="on-object")
        grasp_scores = np.zeros((ROTATIONS, *shape), np.float32)
        grasp_allowed = np.zeros(shape, bool)
        objects = []
        for label, centre in enumerate(centres, start=1):
            region = labels == label
            phi, narrow, long_phi = self._narrow_side(region, res)
            k = _bin(phi) % (ROTATIONS // 2)
            height = float(depth[centre])
            graspable = narrow <= OPEN_GAP - 2 * GRASP_CLEARANCE and self._jaws_clear(
                depth, region, centre, _bin_angle(k), height, res)
            grasp_allowed[centre] = True
            if graspable:
                grasp_scores[k][centre] = height
            objects.append({"centre": centre, "k": k, "height": height, "graspable": graspable,
                            "long_phi": long_phi})
        push_allowed = push_mask(depth, resolution=res)
        masks = {"grasp": grasp_allowed, "push": push_allowed}
        graspable = [o for o in objects if o["graspable"]]
        if graspable:
            best = max(graspable, key=lambda o: o["height"])
            primitive = Primitive("grasp", pixel_to_base(*best["centre"], heightmaps), _bin_angle(best["k"]),
                                  pixel=best["centre"], rotation=best["k"])
            return Decision(primitive, best["height"], {"grasp": grasp_scores}, masks)
        push = self._choose_push(objects, push_allowed, heightmaps)
        push_scores = np.zeros((ROTATIONS, *shape), np.float32)
        if push is None:  # nothing seen at all: a harmless push across the workspace centre
            centre = (shape[0] // 2, shape[1] // 2)
            primitive = Primitive("push", pixel_to_base(*centre, heightmaps), 0.0, pixel=centre, rotation=0)
            return Decision(primitive, 0.0, {"grasp": grasp_scores, "push": push_scores}, masks)
        pixel, k, score = push
        push_scores[k][pixel] = score
        position = pixel_to_base(*pixel, heightmaps)
        primitive = Primitive("push", position, _bin_angle(k), pixel=pixel, rotation=k)
        return Decision(primitive, score, {"grasp": grasp_scores, "push": push_scores}, masks)

    def observe_outcome(self, decision: Decision, outcome: Outcome, next_heightmaps: Heightmaps) -> None:
        """Scripted: nothing to learn."""

    # -- helpers ------------------------------------------------------------------------------------

    @staticmethod
    def _narrow_side(region: np.ndarray, res: float) -> tuple[float, float, float]:
        """(angle of the narrow side, its width in metres, angle of the long side) of the region's
        minimum-area rectangle; angles in the Base xy-plane (col ~ x, row ~ y)."""
        rows, cols = np.nonzero(region)
        points = np.column_stack([cols, rows]).astype(np.float32)
        corners = cv2.boxPoints(cv2.minAreaRect(points))
        edge_a, edge_b = corners[1] - corners[0], corners[2] - corners[1]
        if np.linalg.norm(edge_a) > np.linalg.norm(edge_b):
            edge_a, edge_b = edge_b, edge_a
        narrow, wide = edge_a, edge_b
        width = (float(np.linalg.norm(narrow)) + 1.0) * res  # +1: pixel centres to pixel edges
        return float(np.arctan2(narrow[1], narrow[0])), width, float(np.arctan2(wide[1], wide[0]))

    def _jaws_clear(self, depth: np.ndarray, region: np.ndarray, centre: tuple[int, int], phi: float,
                    height: float, res: float) -> bool:
        """Both open jaws land on nothing taller than their tips at the grasp height."""
        p = self.params
        tcp = max(height - p.grasp_depth, p.min_tcp_height)
        tips = tcp - JAW_TIP_BEYOND_TCP
        footprint = _jaw_footprint(depth.shape, centre, phi, res) & ~region
        return not footprint.any() or float(depth[footprint].max()) < tips - LANDING_MARGIN

    @staticmethod
    def _choose_push(objects: list[dict], ring: np.ndarray, heightmaps: Heightmaps) -> tuple | None:
        """(start pixel, rotation bin, score) pushing the highest object away from its neighbour."""
        if not objects or not ring.any():
            return None
        ws = heightmaps.workspace
        res = heightmaps.resolution
        ring_rows, ring_cols = np.nonzero(ring)
        for target in sorted(objects, key=lambda o: -o["height"]):
            r0, c0 = target["centre"]
            others = [o["centre"] for o in objects if o is not target]
            if others:
                nearest = min(others, key=lambda rc: (rc[0] - r0) ** 2 + (rc[1] - c0) ** 2)
                preferred = np.arctan2(r0 - nearest[0], c0 - nearest[1])
            else:
                preferred = target["long_phi"]
            x0, y0, _ = pixel_to_base(r0, c0, heightmaps)
            order = sorted(range(ROTATIONS), key=lambda k: -np.cos(_bin_angle(k) - preferred))
            for k in order:
                phi = _bin_angle(k)
                if np.cos(phi - preferred) < 0:
                    break
                end_x, end_y = x0 + 0.05 * np.cos(phi), y0 + 0.05 * np.sin(phi)
                if not (ws.x_min + EDGE_MARGIN <= end_x <= ws.x_max - EDGE_MARGIN
                        and ws.y_min + EDGE_MARGIN <= end_y <= ws.y_max - EDGE_MARGIN):
                    continue
                # ring pixels behind the object on the push line (within half a jaw width of it)
                back = np.array([-np.cos(phi), -np.sin(phi)])
                rel = np.column_stack([ring_cols - c0, ring_rows - r0]).astype(float)
                along = rel @ back
                off = np.abs(rel @ np.array([-back[1], back[0]]))
                candidates = np.nonzero((along > 0) & (off <= JAW_PLATE_ACROSS / 2 / res))[0]
                if candidates.size:
                    pick = candidates[np.argmin(along[candidates])]
                    score = 0.5 * float(np.cos(phi - preferred))
                    return (int(ring_rows[pick]), int(ring_cols[pick])), k, score
        return None


@register_policy("heuristic")
def make_heuristic_policy(**_options: object) -> HeuristicPolicy:
    """The registry's factory; the learned policy's options (checkpoint, ...) do not apply here."""
    return HeuristicPolicy()
