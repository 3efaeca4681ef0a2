"""A primitive kind's Q-map in one byte a pixel: what the recording stores and the heat maps draw.

A policy's (R, H, W) float32 scores are 3.2 MB a kind a decision; its 256 colours and a recorded
tensor need no more than a byte (a float tensor cost ~10 ms to log, its levels ~3). Level 0 marks
a pixel without a score (masked out), so that a recording tells it from the lowest score.
The sinks' process quantises. Tried and not kept: quantising in the run's forwarder thread, so
that a quarter of the bytes crossed the sinks' ring: there, beside the loop's Python, each call
waited to take the GIL back (~10 ms CPU and ~50 ms wall a decision, ~1 ms alone), and the loop's
simulated last-level misses did not fall (bench_loop_instructions --cache-sim).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

NO_SCORE = 0  # the level of a pixel without a finite score (masked out: -inf or NaN)
TOP_LEVEL = 255  # levels 1 .. TOP_LEVEL spread evenly over the finite scores' low .. high


@dataclass(frozen=True)
class QuantisedScores:
    """(R, H, W) scores as uint8 levels: q = low + (level - 1) / (TOP_LEVEL - 1) * (high - low) to
    within 0.2 % of the range; level NO_SCORE where the score was not finite."""

    levels: np.ndarray  # (R, H, W) uint8
    low: float  # the smallest finite score (0 when none was finite)
    high: float  # the largest

    @classmethod
    def of(cls, maps: np.ndarray) -> QuantisedScores:
        """`maps` ((R, H, W) or (H, W) scores) as levels."""
        maps = np.asarray(maps, dtype=np.float32)
        if maps.ndim == 2:
            maps = maps[None]
        low, high = float(maps.min()), float(maps.max())  # NaN propagates, an inf is the min or max
        valid = None
        if not (math.isfinite(low) and math.isfinite(high)):  # masked-out pixels (a heuristic's maps)
            valid = np.isfinite(maps)
            if not valid.any():
                return cls(np.full(maps.shape, NO_SCORE, np.uint8), 0.0, 0.0)
            low = float(np.min(maps, where=valid, initial=np.inf))
            high = float(np.max(maps, where=valid, initial=-np.inf))
        rows = np.ascontiguousarray(maps).reshape(-1, maps.shape[-1])  # OpenCV: one 2-D pass
        scale = (TOP_LEVEL - 1) / (high - low) if high > low else 0.0
        # saturate(round(|scale * q + 1 - scale * low|)): 1 .. TOP_LEVEL for low <= q <= high
        levels = cv2.convertScaleAbs(rows, alpha=scale, beta=1.0 - low * scale).reshape(maps.shape)
        if valid is not None:
            levels[~valid] = NO_SCORE
        return cls(levels, low, high)

    @property
    def rotations(self) -> int:
        return self.levels.shape[0]

    def scores(self, rotation: int | None = None) -> np.ndarray:
        """(H, W) float32 scores of one rotation bin, or their maximum over rotations (None); NaN
        where there is no score. The maximum of levels is the level of the maximum, and a pixel
        with no score in any rotation stays NO_SCORE."""
        levels = self.levels.max(axis=0) if rotation is None else self.levels[rotation]
        step = np.float32((self.high - self.low) / (TOP_LEVEL - 1))
        scores = (levels.astype(np.float32) - 1) * step + np.float32(self.low)
        scores[levels == NO_SCORE] = np.nan
        return scores
