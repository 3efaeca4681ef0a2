"""Q-maps and masks as images: which map to show, and colour-mapping scores into RGBA.

Both viewers use these so a heat map looks the same live (Viser) and in a recording (Rerun).
A Q-map arrives as (R, H, W) scores per primitive kind, rotation bin k meaning phi = k * 2 pi / R
(twin/types.py); pixels outside the policy's mask may be -inf or NaN and are drawn transparent.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from matplotlib import colormaps

from viewer.scores import QuantisedScores

COLORMAP = "turbo"
MASK_COLORS = {"grasp": (40, 220, 90), "push": (60, 140, 255)}  # RGB per mask kind
OTHER_MASK_COLOR = (240, 200, 40)
SPARSE_PIXELS = 200  # masks with fewer pixels are drawn as dots
LEVELS = 256  # colours in the colour map's lookup table (matplotlib's own resolution for "turbo")
COLOR_TABLE = colormaps[COLORMAP](np.linspace(0.0, 1.0, LEVELS), bytes=True)[:, :3].copy()  # (256, 3) uint8


@dataclass(frozen=True)
class QMapChoice:
    """Which Q-map to show: a primitive kind ("chosen" = the kind the policy picked) and a rotation
    bin, or None for the maximum over rotations."""

    kind: str
    rotation: int | None = None

    @property
    def label(self) -> str:
        if self.rotation is None:
            return f"{self.kind} · max over rotations"
        return f"{self.kind} · rotation {self.rotation}"


def qmap_choices(kinds: list[str], rotations: int) -> list[QMapChoice]:
    """Every choice a user can pick: the chosen kind first, then each kind's max and rotations."""
    choices = [QMapChoice("chosen")]
    for kind in kinds:
        choices.append(QMapChoice(kind))
        choices.extend(QMapChoice(kind, k) for k in range(rotations))
    return choices


def select_scores(q_maps: dict[str, np.ndarray], choice: QMapChoice, chosen_kind: str) -> np.ndarray | None:
    """The (H, W) scores for `choice` (NaN: no score), or None when the decision carries no such map;
    through the recording's levels (viewer.scores), so that the page shows what a recording keeps."""
    kind = chosen_kind if choice.kind == "chosen" else choice.kind
    maps = q_maps.get(kind)
    if maps is None:
        return None
    quantised = QuantisedScores.of(maps)
    if choice.rotation is not None and not 0 <= choice.rotation < quantised.rotations:
        return None
    return quantised.scores(choice.rotation)


def spread_sparse(scores: np.ndarray, radius: int = 3) -> np.ndarray:
    """Scores with isolated peaks widened to discs of `radius` pixels (a grey dilation), when fewer
    than SPARSE_PIXELS pixels rise above the minimum: a heuristic policy scores one pixel per object,
    which would be invisible at 1.3 mm per pixel. Dense maps (a trained net's) come back unchanged."""
    scores = np.asarray(scores, dtype=np.float32)
    valid = np.isfinite(scores)
    if not valid.any():
        return scores
    low = float(scores[valid].min())
    raised = int(np.count_nonzero(scores[valid] > low))
    if not 0 < raised < SPARSE_PIXELS:
        return scores
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    spread = cv2.dilate(np.where(valid, scores, low).astype(np.float32), disc)
    return np.where(valid | (spread > low), spread, np.nan).astype(np.float32)


def heat_rgba(scores: np.ndarray, alpha: float = 0.8, fade: float = 0.0) -> np.ndarray:
    """(H, W) scores -> (H, W, 4) uint8 colour-mapped from their own min..max; invalid pixels clear.

    With `fade` > 0 low scores are more transparent (alpha falls to alpha * (1 - fade) at the
    minimum), so the scene shows through where the policy sees nothing."""
    scores = np.asarray(scores, dtype=np.float32)
    valid = np.isfinite(scores)
    if not valid.any():
        return np.zeros((*scores.shape, 4), dtype=np.uint8)
    all_valid = bool(valid.all())
    finite = scores if all_valid else scores[valid]
    low, high = float(finite.min()), float(finite.max())
    # level = floor(normalised * 256) clipped to 255: the colour matplotlib's colormap would give
    scale = np.float32(LEVELS / (high - low) if high > low else 0.0)
    base = np.float32(0.0 if high > low else LEVELS / 2)
    levels = np.clip((scores - np.float32(low)) * scale + base, 0, LEVELS - 1)
    if not all_valid:
        levels[~valid] = 0
    opacities = np.round(255 * alpha * (1.0 - fade * (1.0 - np.arange(LEVELS) / (LEVELS - 1))))
    table = np.concatenate([COLOR_TABLE, opacities.astype(np.uint8)[:, None]], axis=1)  # level -> RGBA
    rgba = np.take(table, levels.astype(np.uint8), axis=0)
    if not all_valid:
        rgba[~valid] = 0
    return rgba


def heat_rgb(scores: np.ndarray) -> np.ndarray:
    """(H, W) scores -> (H, W, 3) uint8 colour-mapped image; invalid pixels black (for recordings)."""
    return heat_rgba(scores, alpha=1.0)[..., :3].copy()


def masks_rgba(masks: dict[str, np.ndarray], alpha: float = 0.45, dot_radius: int = 3) -> np.ndarray | None:
    """Overlay of the boolean masks, one colour per kind (grasp green, push blue); None if no masks.

    Sparse masks (VPG's grasp mask is one pixel per object centre) are drawn as dots of
    `dot_radius` pixels so they can be seen; the push ring is drawn as is."""
    overlay = None
    for kind, mask in masks.items():
        mask = np.asarray(mask, dtype=bool)
        if 0 < mask.sum() < SPARSE_PIXELS:
            disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dot_radius + 1, 2 * dot_radius + 1))
            mask = cv2.dilate(mask.astype(np.uint8), disc).astype(bool)
        if overlay is None:
            overlay = np.zeros((*mask.shape, 4), dtype=np.uint8)
        overlay[mask, :3] = MASK_COLORS.get(kind, OTHER_MASK_COLOR)
        overlay[mask, 3] = int(round(alpha * 255))
    return overlay


def segmentation_of_masks(masks: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[int, str]] | None:
    """Masks as one uint8 class image (0 = none, k = k-th kind; later kinds win) with class labels."""
    if not masks:
        return None
    labels = {}
    classes = None
    for index, (kind, mask) in enumerate(sorted(masks.items()), start=1):
        mask = np.asarray(mask, dtype=bool)
        if classes is None:
            classes = np.zeros(mask.shape, dtype=np.uint8)
        classes[mask] = index
        labels[index] = kind
    return classes, labels
