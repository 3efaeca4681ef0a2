"""A scripted policy so the whole loop runs without learning: grasp the highest graspable object at its
centre, across its narrow side; push when nothing looks graspable.

"Graspable" at a rotation: the object's width along it fits the open jaws with room to spare, and
both open jaws would land on nothing taller than their tips at the grasp height (so a block pressed
against another is not graspable from that side). Of the rotations that qualify, the narrowest wins.
A push starts in perception's push ring beside the blocked object and moves it away from its
nearest neighbour, towards the inside of the workspace.
Angles are snapped to the 16 rotation bins the learned policy uses, so the two are comparable.
"""

from __future__ import annotations

import numpy as np

from twin.description import JAW_TIP_BEYOND_TCP
from twin.motion import DEFAULT_PARAMS, MotionParams
from twin.perception import object_centres, pixel_to_base, push_mask, segment_objects
from twin.perception.jaws import OPEN_GAP, open_jaw_footprint
from twin.perception.masks import JAW_PLATE_ACROSS
from twin.policies import register_policy
from twin.policies.base import Decision
from twin.types import Heightmaps, Outcome, Primitive

ROTATIONS = 16
GRASP_CLEARANCE = 0.0  # per side beyond the measured width (which already adds a pixel, ~0.7 mm a side)
LANDING_MARGIN = 0.003  # jaw tips must clear whatever is below them by this much
EDGE_MARGIN = 0.04  # a push should leave its object this far inside the workspace
FAILED_PUSH_RADIUS_PX = 8  # a push starting this close to one that changed nothing counts as the same


def _bin_angle(k: int) -> float:
    return k * 2 * np.pi / ROTATIONS


def _only_target_between(
    labels: np.ndarray, start: tuple[int, int], end: tuple[int, int], label: int
) -> bool:
    """No other object lies on the line from the push's start to the target: the push moves the
    target first, not a neighbour into it."""
    count = int(np.ceil(np.hypot(end[0] - start[0], end[1] - start[1]))) + 1
    rows = np.round(np.linspace(start[0], end[0], count)).astype(int)
    cols = np.round(np.linspace(start[1], end[1], count)).astype(int)
    seen = labels[rows, cols]
    return bool(np.all((seen == 0) | (seen == label)))


def _others_ahead(
    labels: np.ndarray, centre: tuple[int, int], phi: float, label: int, length: float, res: float
) -> bool:
    """Another object in the corridor the target sweeps (a jaw wide, the push plus a block long):
    the push would shove it too, maybe out of the workspace."""
    rows, cols = np.nonzero((labels > 0) & (labels != label))
    if rows.size == 0:
        return False
    d_col, d_row = cols - centre[1], rows - centre[0]
    along = d_col * np.cos(phi) + d_row * np.sin(phi)
    across = np.abs(d_row * np.cos(phi) - d_col * np.sin(phi))
    reach = (length + 0.03) / res
    return bool(np.any((along > 0) & (along < reach) & (across < JAW_PLATE_ACROSS / res)))


class HeuristicPolicy:
    """Highest graspable object first; otherwise push a blocked object away from its neighbour."""

    def __init__(self, params: MotionParams = DEFAULT_PARAMS) -> None:
        self.params = params
        self._failed_pushes: list[tuple[tuple[int, int], int]] = []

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
            widths = self._extents(region, centre, res)
            height = float(depth[centre])
            grasp_allowed[centre] = True
            # every rotation whose jaws fit across the object and land beside it; narrowest first
            fitting = [k for k in np.argsort(widths) if widths[k] <= OPEN_GAP - 2 * GRASP_CLEARANCE]
            clear = [int(k) for k in fitting
                     if self._jaws_clear(depth, region, centre, _bin_angle(int(k)), height, res)]
            for k in clear:
                grasp_scores[k][centre] = grasp_scores[k + ROTATIONS // 2][centre] = height
            narrowest = clear[0] if clear else int(np.argmin(widths))
            objects.append({"label": label, "centre": centre, "k": narrowest,
                            "height": height, "graspable": bool(clear),
                            "long_phi": _bin_angle(int(np.argmax(widths)))})
        push_allowed = push_mask(depth, resolution=res)
        masks = {"grasp": grasp_allowed, "push": push_allowed}
        graspable = [o for o in objects if o["graspable"]]
        maps = {"grasp": grasp_scores, "push": np.zeros((ROTATIONS, *shape), np.float32)}
        push = None if graspable else self._choose_push(objects, labels, push_allowed, heightmaps)
        if graspable or (push is None and objects):
            # the highest graspable object; with none, and no safe push either (say, a block against
            # the workspace edge), a grasp at the highest object's narrowest rotation is the best try
            best = max(graspable or objects, key=lambda o: o["height"])
            primitive = Primitive("grasp", pixel_to_base(*best["centre"], heightmaps), _bin_angle(best["k"]),
                                  pixel=best["centre"], rotation=best["k"])
            return Decision(primitive, best["height"] if graspable else 0.0, maps, masks)
        if push is None:  # nothing seen at all: a harmless push across the workspace centre
            centre = (shape[0] // 2, shape[1] // 2)
            primitive = Primitive("push", pixel_to_base(*centre, heightmaps), 0.0, pixel=centre, rotation=0)
            return Decision(primitive, 0.0, maps, masks)
        pixel, k, score = push
        maps["push"][k][pixel] = score
        position = pixel_to_base(*pixel, heightmaps)
        primitive = Primitive("push", position, _bin_angle(k), pixel=pixel, rotation=k)
        return Decision(primitive, score, maps, masks)

    def observe_outcome(self, decision: Decision, outcome: Outcome, next_heightmaps: Heightmaps,
                        terminal: bool = False) -> None:
        """Scripted, nothing to learn; but remember pushes that changed nothing until something works
        (or the episode ends)."""
        primitive = decision.primitive
        if outcome.success or terminal:
            self._failed_pushes.clear()
        elif primitive.kind == "push" and primitive.pixel is not None and primitive.rotation is not None:
            self._failed_pushes.append((primitive.pixel, primitive.rotation))

    # -- helpers ------------------------------------------------------------------------------------

    @staticmethod
    def _extents(region: np.ndarray, centre: tuple[int, int], res: float) -> np.ndarray:
        """The opening (metres) the jaws need to close around the object at `centre`, for each of
        the first ROTATIONS / 2 bin directions (the other half are the same lines): twice the
        farthest object pixel from the centre along the closing direction, counting only the band
        the 19 mm wide jaws sweep (an elongated block's far corners do not matter)."""
        rows, cols = np.nonzero(region)
        d_col, d_row = cols - centre[1], rows - centre[0]
        angles = np.arange(ROTATIONS // 2) * 2 * np.pi / ROTATIONS
        along = np.outer(d_col, np.cos(angles)) + np.outer(d_row, np.sin(angles))
        across = np.outer(d_row, np.cos(angles)) - np.outer(d_col, np.sin(angles))
        in_band = np.abs(across) <= JAW_PLATE_ACROSS / 2 / res
        reach = np.where(in_band, np.abs(along), 0.0).max(axis=0)
        return (2 * reach + 1.0) * res  # +1: pixel centres to pixel edges

    def _jaws_clear(self, depth: np.ndarray, region: np.ndarray, centre: tuple[int, int], phi: float,
                    height: float, res: float) -> bool:
        """Both open jaws land on nothing taller than their tips at the grasp height."""
        p = self.params
        tcp = float(p.grasp_tcp_height(height))
        tips = tcp - JAW_TIP_BEYOND_TCP
        footprint = open_jaw_footprint(depth.shape, centre, phi, res) & ~region
        return not footprint.any() or float(depth[footprint].max()) < tips - LANDING_MARGIN

    def _choose_push(
        self, objects: list[dict], labels: np.ndarray, ring: np.ndarray, heightmaps: Heightmaps
    ) -> tuple | None:
        """(start pixel, rotation bin, score): the best push over all objects and 16 directions.

        Preferred: away from the object's nearest neighbour (or along its long side when alone),
        higher objects first, not into another object. Never a push that leaves the target less than
        EDGE_MARGIN inside the workspace, nor one that just changed nothing (it would again)."""
        if not objects or not ring.any():
            return None
        ws, res = heightmaps.workspace, heightmaps.resolution
        ring_rows, ring_cols = np.nonzero(ring)
        best: tuple | None = None
        tallest = max(o["height"] for o in objects) or 1.0
        for target in objects:
            r0, c0 = target["centre"]
            others = [o["centre"] for o in objects if o is not target]
            if others:
                nearest = min(others, key=lambda rc: (rc[0] - r0) ** 2 + (rc[1] - c0) ** 2)
                preferred = np.arctan2(r0 - nearest[0], c0 - nearest[1])
            else:
                preferred = target["long_phi"]
            x0, y0, _ = pixel_to_base(r0, c0, heightmaps)
            for k in range(ROTATIONS):
                phi = _bin_angle(k)
                length = self.params.push_length
                end_x, end_y = x0 + length * np.cos(phi), y0 + length * np.sin(phi)
                if not (ws.x_min + EDGE_MARGIN <= end_x <= ws.x_max - EDGE_MARGIN
                        and ws.y_min + EDGE_MARGIN <= end_y <= ws.y_max - EDGE_MARGIN):
                    continue  # it would push the object towards the edge: it could leave
                # ring pixels behind the object on the push line (within half a jaw width of it)
                back = np.array([-np.cos(phi), -np.sin(phi)])
                rel = np.column_stack([ring_cols - c0, ring_rows - r0]).astype(float)
                along = rel @ back
                off = np.abs(rel @ np.array([-back[1], back[0]]))
                candidates = np.nonzero((along > 0) & (off <= JAW_PLATE_ACROSS / 2 / res))[0]
                if not candidates.size:
                    continue
                pick = candidates[np.argmin(along[candidates])]
                pixel = (int(ring_rows[pick]), int(ring_cols[pick]))
                if self._failed_recently(pixel, k) or not _only_target_between(labels, pixel, (r0, c0),
                                                                                target["label"]):
                    continue
                ahead = _others_ahead(labels, (r0, c0), phi, target["label"], length, res)
                score = float(np.cos(phi - preferred)) + target["height"] / tallest - (1.0 if ahead else 0.0)
                if best is None or score > best[2]:
                    best = (pixel, k, score)
        return best

    def _failed_recently(self, pixel: tuple[int, int], k: int) -> bool:
        return any(k == fk and np.hypot(pixel[0] - fr, pixel[1] - fc) <= FAILED_PUSH_RADIUS_PX
                   for (fr, fc), fk in self._failed_pushes)


@register_policy("heuristic")
def make_heuristic_policy(**_options: object) -> HeuristicPolicy:
    """The registry's factory; the learned policy's options (checkpoint, ...) do not apply here."""
    return HeuristicPolicy()
