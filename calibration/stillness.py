"""Waiting until the arm is really still before a view is sampled (no "tf lag" samples).

A view taken while the arm still moves or rings pairs a camera image with joints from another
instant. The detector keeps a window of joint readings and calls the arm still when every joint's
readings over the last `window_s` seconds stay within `tolerance_rad` (so encoder noise alone does
not count as motion, but a drift of a few hundredths of a degree does). The joints returned are the
window's mean, which also averages encoder noise.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from twin.errors import RuntimeFault
from twin.interfaces import Robot

DEFAULT_WINDOW_S = 0.3
DEFAULT_TOLERANCE_RAD = np.radians(0.02)


class NotStillError(RuntimeFault):
    """The arm did not come to rest within the time allowed."""


class Clock(Protocol):
    """Time as the robot experiences it: wall time on the real cell, physics time in the twin."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)


@dataclass
class StillnessDetector:
    window_s: float = DEFAULT_WINDOW_S
    tolerance_rad: float = DEFAULT_TOLERANCE_RAD
    _samples: deque = field(default_factory=deque, init=False, repr=False)

    def reset(self) -> None:
        self._samples.clear()

    def update(self, t: float, joints: np.ndarray) -> bool:
        """Add a reading; True once the last `window_s` seconds of readings are all within tolerance."""
        self._samples.append((t, np.asarray(joints, dtype=float)))
        while len(self._samples) > 1 and t - self._samples[1][0] >= self.window_s:
            self._samples.popleft()
        if t - self._samples[0][0] < self.window_s:
            return False
        stacked = self.window()
        return bool(np.all(stacked.max(axis=0) - stacked.min(axis=0) <= self.tolerance_rad))

    def window(self) -> np.ndarray:
        return np.stack([q for _, q in self._samples])

    def mean_joints(self) -> np.ndarray:
        return self.window().mean(axis=0)


def wait_until_still(
    robot: Robot,
    clock: Clock,
    detector: StillnessDetector | None = None,
    period_s: float = 0.01,
    timeout_s: float = 5.0,
) -> np.ndarray:
    """Poll the joints until the arm is still; return the mean joints over the still window."""
    detector = detector or StillnessDetector()
    detector.reset()
    start = clock.now()
    while True:
        now = clock.now()
        if detector.update(now, robot.joint_positions()):
            return detector.mean_joints()
        if now - start > timeout_s:
            spread = np.degrees(np.ptp(detector.window(), axis=0)).max()
            raise NotStillError(
                f"arm not still after {timeout_s:.1f} s: joints moved {spread:.3f} deg within "
                f"{detector.window_s} s (tolerance {np.degrees(detector.tolerance_rad):.3f} deg)"
            )
        clock.sleep(period_s)
