"""A depth-noise model of the Intel RealSense D415, for rendered (perfect) depth images.

What it adds, and why each part is there (numbers: cell-hardware.md, Intel's D400 tuning paper):
- Gaussian depth noise with RMS_z = z^2 * subpixel / (f_px * B): stereo depth error grows with the
  square of the distance. f_px = 617 px (640x480), B = 55 mm, subpixel = 0.08 give 0.38 mm at
  0.4 m, 0.85 mm at 0.6 m, 1.5 mm at 0.8 m.
- Stereo occlusion holes: depth is computed in the left imager's frame and the right imager sits
  B to its right (+x in the image), so background just left of a nearer object, and the image's
  leftmost columns, are not seen by the right imager and come back as 0. The band is as wide as the
  disparity difference, d = f_px * B / z (about 3 px beside a 3 cm block at 0.6 m).
- Dropout at depth edges: the matching window straddles the step, so pixels next to a jump larger
  than `edge_jump` lose their depth with probability `edge_dropout`.
- Optionally dark pixels (r + g + b below `dark_threshold`) drop out with probability
  `dark_dropout`: too little texture for the stereo match. Off by default.
- Optionally depth is rounded to `depth_unit` (the D415 reports 1 mm steps by default). Off by
  default, so the RMS law above holds exactly.
All randomness comes from one numpy Generator seeded at construction: same seed, same noise.
"""

from __future__ import annotations

import cv2
import numpy as np

from twin.errors import TwinError

_FAR_M = 100.0  # stands in for "no depth" when looking for depth steps


class D415DepthNoise:
    """Seedable D415-like corruption of a depth image in metres (0 = no depth)."""

    def __init__(
        self,
        baseline: float = 0.055,
        fx: float = 617.0,
        seed: int | np.random.Generator | None = 0,
        subpixel: float = 0.08,
        occlusion: bool = True,
        edge_jump: float = 0.01,
        edge_dropout: float = 0.3,
        dark_threshold: int | None = None,
        dark_dropout: float = 0.5,
        depth_unit: float | None = None,
    ) -> None:
        for name, value in (
            ("baseline", baseline),
            ("fx", fx),
            ("subpixel", subpixel),
            ("edge_jump", edge_jump),
        ):
            if not value > 0:
                raise TwinError(f"D415 noise {name} = {value}: expected a positive number")
        for name, value in (("edge_dropout", edge_dropout), ("dark_dropout", dark_dropout)):
            if not 0.0 <= value <= 1.0:
                raise TwinError(f"D415 noise {name} = {value}: expected a probability in [0, 1]")
        if depth_unit is not None and not depth_unit > 0:
            raise TwinError(
                f"D415 noise depth_unit = {depth_unit}: expected a positive step in metres or None"
            )
        self.baseline = baseline
        self.fx = fx
        self.subpixel = subpixel
        self.occlusion = occlusion
        self.edge_jump = edge_jump
        self.edge_dropout = edge_dropout
        self.dark_threshold = dark_threshold
        self.dark_dropout = dark_dropout
        self.depth_unit = depth_unit
        self.rng = np.random.default_rng(seed)

    def rms(self, z: np.ndarray | float) -> np.ndarray | float:
        """Depth noise RMS in metres at distance z metres."""
        return z * z * np.float32(self.subpixel / (self.fx * self.baseline))

    def apply(self, depth: np.ndarray, rgb: np.ndarray | None = None) -> np.ndarray:
        """A noisy copy of `depth` (H, W) float metres; `rgb` (H, W, 3) is needed for dark dropout."""
        clean = np.asarray(depth, dtype=np.float32)
        if clean.ndim != 2:
            raise TwinError(f"depth image shape {clean.shape}: expected (H, W)")
        valid = clean > 0  # NaN compares False
        clean = np.where(valid & (clean < np.inf), clean, np.float32(0.0))
        valid &= clean > 0
        noisy = self.rng.standard_normal(clean.shape, dtype=np.float32)
        noisy *= self.rms(clean)
        noisy += clean
        holes = ~valid
        if self.occlusion:
            holes |= self._occluded(clean, valid)
        if self.edge_dropout > 0:
            holes |= self._drop(self._edges(clean, valid), self.edge_dropout)
        if self.dark_threshold is not None:
            if rgb is None or np.asarray(rgb).shape != clean.shape + (3,):
                raise TwinError(f"dark-pixel dropout needs rgb of shape {clean.shape + (3,)}")
            dark = np.asarray(rgb, dtype=np.int32).sum(axis=2) < self.dark_threshold
            holes |= self._drop(dark, self.dark_dropout)
        if self.depth_unit is not None:
            noisy = np.round(noisy / self.depth_unit) * np.float32(self.depth_unit)
        noisy[holes | (noisy <= 0)] = 0.0
        return noisy

    def _drop(self, candidates: np.ndarray, probability: float) -> np.ndarray:
        """Each candidate pixel independently, with `probability`."""
        dropped = np.zeros_like(candidates)
        where = np.flatnonzero(candidates)
        dropped.ravel()[where[self.rng.random(where.size) < probability]] = True
        return dropped

    def _occluded(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Pixels whose match in the right imager is hidden by a nearer pixel to their right, or
        falls off the right image's left edge.

        Pixel u is hidden when some u + k (k >= 1) has a disparity larger by at least k. That needs a
        jump of >= 1 px of disparity between two neighbours somewhere in (u, u + k], so only pixels
        up to `span` columns left of such a jump are tested (a few percent of the image)."""
        disparity = np.divide(
            np.float32(self.fx * self.baseline), depth, out=np.zeros_like(depth), where=valid
        )
        cols = np.arange(depth.shape[1], dtype=np.float32)
        hidden = valid & (cols[None, :] < disparity)  # off the right image
        if not valid.any():
            return hidden
        span = min(int(np.ceil(disparity.max() - disparity[valid].min())), depth.shape[1] - 1)
        if span < 1:
            return hidden
        jump = np.zeros(depth.shape, np.uint8)
        jump[:, :-1] = disparity[:, 1:] - disparity[:, :-1] >= 1.0  # between column u and u + 1
        # candidates: a jump within the next `span` columns (anchor 0: the window looks right)
        near_jump = cv2.dilate(jump, np.ones((1, span), np.uint8), anchor=(0, 0)).astype(bool)
        candidates = np.flatnonzero(near_jump & valid)
        width = depth.shape[1]
        col = candidates % width
        flat = disparity.ravel()
        own = flat[candidates]
        blocked = np.zeros(candidates.size, bool)
        for k in range(1, span + 1):
            inside = col + k < width
            blocked[inside] |= flat[candidates[inside] + k] - k >= own[inside]
        hidden.ravel()[candidates[blocked]] = True
        return hidden

    def _edges(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Valid pixels within one pixel of a depth step larger than edge_jump (a pixel without
        depth counts as far away, so the rim of a hole is an edge too)."""
        filled = np.where(valid, depth, np.float32(_FAR_M))
        kernel = np.ones((3, 3), np.uint8)
        return valid & (cv2.morphologyEx(filled, cv2.MORPH_GRADIENT, kernel) > self.edge_jump)
