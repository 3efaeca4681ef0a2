"""Limits every joint trajectory is checked against before it is executed (sim and real alike).

The same `SafetyLimits.check_joint_trajectory` runs before the MuJoCo arm moves and before the real
arm's driver sends a command, so a plan that passes in the twin passes on the cell. Between the given
waypoints the arm moves by linear joint interpolation, so the check also samples the path in between
(at most `max_joint_step` rad apart): a swing that dips below the table between two safe waypoints
is caught.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.config import CellConfig
from twin.errors import SafetyError

JOINT_LABELS = ("J1", "J2", "J3", "J4", "J5", "J6")


@dataclass(frozen=True)
class SafetyLimits:
    """Joint limits (rad), joint speed caps (rad/s), the box the tcp must stay in and the lowest
    height any link point may reach (Base frame, metres)."""

    lower: np.ndarray
    upper: np.ndarray
    max_speed: np.ndarray
    tool_box_min: np.ndarray
    tool_box_max: np.ndarray
    link_floor_z: float
    kinematics: Any
    max_joint_step: float = 0.02  # rad between checked samples of the interpolated path
    tolerance: float = 1e-6

    @classmethod
    def from_config(cls, config: CellConfig, kinematics: Any) -> SafetyLimits:
        """Joint limits from the kinematic model, the rest from the cell's [safety] table."""
        safety = config.safety
        return cls(
            lower=np.asarray(kinematics.lower, dtype=float),
            upper=np.asarray(kinematics.upper, dtype=float),
            max_speed=np.radians(np.asarray(safety.max_joint_speed_deg_s, dtype=float)),
            tool_box_min=np.asarray(safety.tool_box_min, dtype=float),
            tool_box_max=np.asarray(safety.tool_box_max, dtype=float),
            link_floor_z=float(safety.link_floor_z),
            kinematics=kinematics,
        )

    def check_joint_trajectory(
        self, times: np.ndarray, q: np.ndarray, q_start: np.ndarray | None = None
    ) -> None:
        """Raise SafetyError naming the first broken limit and its value; return None when safe.

        `q_start`, when given, is where the arm is at time 0 (then times[0] must be > 0 and the path
        to q[0] is checked too); without it, the arm is taken to be at q[0] at times[0].
        """
        times = np.asarray(times, dtype=float)
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q_start is not None:
            times = np.concatenate([[0.0], times])
            q = np.vstack([np.asarray(q_start, dtype=float)[None, :], q])
        if q.ndim != 2 or q.shape[1] != 6 or len(times) != len(q) or len(q) == 0:
            raise SafetyError(f"trajectory must be K times and K x 6 joints; got {times.shape} and {q.shape}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(q))):
            raise SafetyError("trajectory contains a non-finite time or joint value")
        if times[0] < 0 or np.any(np.diff(times) <= 0):
            raise SafetyError("trajectory times must start at >= 0 s and strictly increase")
        self.check_joint_limits(q)
        self._check_speeds(times, q)
        for sample in self._densify(q):
            self.check_configuration(sample)

    def check_joint_limits(self, q: np.ndarray) -> None:
        """Every row of q inside [lower, upper]."""
        q = np.atleast_2d(q)
        below = q < self.lower - self.tolerance
        above = q > self.upper + self.tolerance
        if below.any() or above.any():
            row, joint = np.argwhere(below | above)[0]
            bound = self.lower[joint] if below[row, joint] else self.upper[joint]
            raise SafetyError(
                f"joint limit: {JOINT_LABELS[joint]} = {np.degrees(q[row, joint]):.2f} deg at waypoint "
                f"{row} is beyond its limit {np.degrees(bound):.2f} deg"
            )

    def _check_speeds(self, times: np.ndarray, q: np.ndarray) -> None:
        """Mean joint speeds between consecutive waypoints against the caps."""
        if len(q) < 2:
            return
        speeds = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
        over = speeds > self.max_speed * (1 + 1e-9)
        if over.any():
            row, joint = np.argwhere(over)[0]
            raise SafetyError(
                f"joint speed cap: {JOINT_LABELS[joint]} would move at {np.degrees(speeds[row, joint]):.1f} "
                f"deg/s between waypoints {row} and {row + 1}; "
                f"cap {np.degrees(self.max_speed[joint]):.1f} deg/s"
            )

    def _densify(self, q: np.ndarray) -> np.ndarray:
        """The waypoints plus linear joint interpolation between them, max_joint_step apart."""
        samples = [q[:1]]
        for start, end in zip(q[:-1], q[1:], strict=True):
            steps = max(1, int(np.ceil(np.max(np.abs(end - start)) / self.max_joint_step)))
            fractions = np.arange(1, steps + 1)[:, None] / steps
            samples.append(start + fractions * (end - start))
        return np.concatenate(samples)

    def check_configuration(self, q: np.ndarray) -> None:
        """One configuration: the tcp inside the tool box, every link point above the floor."""
        tcp = self.kinematics.fk(q, frame="tcp")[:3, 3]
        outside = (tcp < self.tool_box_min - self.tolerance) | (tcp > self.tool_box_max + self.tolerance)
        if outside.any():
            axis = int(np.argmax(outside))
            raise SafetyError(
                f"tool box: tcp {'xyz'[axis]} = {tcp[axis]:.3f} m is outside "
                f"[{self.tool_box_min[axis]:.3f}, {self.tool_box_max[axis]:.3f}] m "
                f"(tcp at {np.round(tcp, 3).tolist()})"
            )
        points = np.asarray(self.kinematics.link_points(q))
        lowest = int(np.argmin(points[:, 2]))
        if points[lowest, 2] < self.link_floor_z - self.tolerance:
            raise SafetyError(
                f"link floor: a link point would reach z = {points[lowest, 2]:.3f} m, below the floor "
                f"{self.link_floor_z:.3f} m (point {np.round(points[lowest], 3).tolist()})"
            )
