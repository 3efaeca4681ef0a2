"""The emulated controller's motion generator: a queue of joint-space segments with speed limits.

A real controller plans each queued command when it starts, from where the previous one ended. PTP
commands become synchronised trapezoidal profiles (every joint starts and stops together) limited
by each joint's top speed and acceleration scaled by PTP speed, override and the command's own
ratio; with smoothing on, a PTP whose successor is already queued blends into it without braking
(an approximation of HRSS's CONT blending). Spline points become linear segments of the commanded
duration stretched by the override.
Override scales time: speeds by override, accelerations by override squared, so a motion at 50 %
takes twice as long along the same path. A change of override applies from the next segment.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from twin.real.hrss_protocol import MotionRequest


@dataclass(frozen=True)
class ArmLimits:
    """Top joint speeds (rad/s) and accelerations (rad/s^2) at 100 % speed and override."""

    max_speed: np.ndarray
    max_accel: np.ndarray

    @classmethod
    def from_speeds_deg(cls, speeds_deg_s: tuple[float, ...], accel_time_s: float) -> ArmLimits:
        """Accelerations that reach each top speed in `accel_time_s` (about 0.3 s on a RA605)."""
        speed = np.radians(np.asarray(speeds_deg_s, dtype=float))
        return cls(speed, speed / accel_time_s)


@dataclass(frozen=True)
class Segment:
    """Joint motion from `start` to `end` over `duration` s, starting at time `t0`: a trapezoid
    in normalised progress with an acceleration ramp of `ramp_in` s and a braking ramp of
    `ramp_out` s (0: the segment starts or ends at cruise speed, blending into its neighbour)."""

    start: np.ndarray
    end: np.ndarray
    t0: float
    duration: float
    ramp_in: float = 0.0
    ramp_out: float = 0.0

    def position(self, t: float) -> np.ndarray:
        if self.duration <= 0:
            return self.end.copy()
        tau = min(max(t - self.t0, 0.0), self.duration)
        return self.start + (self.end - self.start) * self._fraction(tau)

    def _fraction(self, tau: float) -> float:
        total, ramp_in, ramp_out = self.duration, self.ramp_in, self.ramp_out
        peak = 1.0 / (total - 0.5 * (ramp_in + ramp_out))  # normalised cruise speed
        if tau < ramp_in:
            return 0.5 * peak / ramp_in * tau * tau
        if tau <= total - ramp_out:
            return 0.5 * peak * ramp_in + peak * (tau - ramp_in)
        rest = total - tau
        return 1.0 - 0.5 * peak / ramp_out * rest * rest


def ptp_timing(
    distance: np.ndarray, max_speed: np.ndarray, max_accel: np.ndarray, min_accel_time: float = 0.0
) -> tuple[float, float]:
    """(duration, ramp time) of the fastest synchronised trapezoid within every joint's limits.

    With a common normalised profile, joint j peaks at d_j / (T - ta) and accelerates at
    d_j / (ta (T - ta)); both must stay within its limits.
    """
    by_speed = float(np.max(distance / max_speed))
    by_accel = float(np.max(distance / max_accel))
    if by_speed <= 0:
        return 0.0, 0.0
    if by_accel <= by_speed * by_speed:
        cruise_plus_ramp, ramp = by_speed, by_accel / by_speed
    else:  # triangular: never reaches top speed
        ramp = cruise_plus_ramp = math.sqrt(by_accel)
    if ramp < min_accel_time:  # the command asked for a gentler ramp
        ramp = min_accel_time
        cruise_plus_ramp = max(cruise_plus_ramp, ramp, by_accel / ramp)
    return cruise_plus_ramp + ramp, ramp


class MotionQueue:
    """Queued motion requests, turned into segments one at a time as the arm reaches each."""

    def __init__(self, limits: ArmLimits, capacity: int = 1000, spline_time_is_segment: bool = True) -> None:
        self.limits = limits
        self.capacity = capacity
        # ProtocolAssumptions.spline_time_is_segment: False = spline times count from the first point
        # of a stream (a stream ends when the queue runs dry or is aborted).
        self.spline_time_is_segment = spline_time_is_segment
        self._stream_clock = 0.0
        self._moving = False  # the last planned segment ends at speed (a blend is under way)
        self._pending: deque[MotionRequest] = deque()
        self._active: Segment | None = None
        self._hold: np.ndarray | None = None
        self.ptp_speed_pct = 100.0
        self.override_pct = 100.0
        self.finished_at: float | None = None  # time the last segment ended (None while busy)

    def __len__(self) -> int:
        return len(self._pending)

    @property
    def busy(self) -> bool:
        return self._active is not None or bool(self._pending)

    @property
    def executing(self) -> bool:
        return self._active is not None

    @property
    def target(self) -> np.ndarray | None:
        """Where the queue will end up (the last request), or the hold position when idle."""
        if self._pending:
            return np.radians(self._pending[-1].joints_deg)
        if self._active is not None:
            return self._active.end
        return self._hold

    def push(self, request: MotionRequest) -> bool:
        """Queue a request; False when the register is full."""
        if len(self._pending) >= self.capacity:
            return False
        self._pending.append(request)
        self.finished_at = None
        return True

    def abort(self, hold_at: np.ndarray) -> None:
        """Drop everything queued and hold `hold_at` (the measured joints)."""
        self._pending.clear()
        self._active = None
        self._hold = np.array(hold_at, dtype=float)
        self._stream_clock = 0.0
        self._moving = False

    def setpoint(self, t: float, measured: np.ndarray) -> np.ndarray:
        """The joint setpoint at time t; starts the next queued request when the current one ends."""
        while True:
            if self._active is not None and t < self._active.t0 + self._active.duration:
                return self._active.position(t)
            if self._active is not None:
                self._hold = self._active.end
                start_time = self._active.t0 + self._active.duration
                self._active = None
                if not self._pending:
                    self.finished_at = start_time
            else:
                start_time = t
            if not self._pending:
                self._stream_clock = 0.0
                self._moving = False
                if self._hold is None:
                    self._hold = np.array(measured, dtype=float)
                return self._hold.copy()
            start = self._hold if self._hold is not None else np.array(measured, dtype=float)
            self._active = self._plan(self._pending.popleft(), start, start_time)

    def _plan(self, request: MotionRequest, start: np.ndarray, t0: float) -> Segment:
        end = np.radians(np.asarray(request.joints_deg, dtype=float))
        time_scale = self.override_pct / 100.0
        if request.kind == "spline":
            stamp = float(request.time_s or 0.0)
            span = stamp if self.spline_time_is_segment else stamp - self._stream_clock
            self._stream_clock = stamp
            self._moving = True
            return Segment(start, end, t0, max(span, 0.0) / time_scale)
        ratio = self.ptp_speed_pct / 100.0 * time_scale
        if request.ratio_pct is not None:
            ratio *= request.ratio_pct / 100.0
        distance = np.abs(end - start)
        duration, ramp = ptp_timing(
            distance,
            self.limits.max_speed * ratio,
            self.limits.max_accel * ratio * time_scale,
            (request.acc_time_s or 0.0) / time_scale,
        )
        # Smoothing (HRSS CONT) blends into the next queued motion: no braking before it, and no
        # acceleration after a blended predecessor. Without smoothing every PTP stops at its target.
        ramp_in = 0.0 if request.smoothing and self._moving else ramp
        ramp_out = 0.0 if request.smoothing and self._pending else ramp
        self._moving = ramp_out == 0.0
        if ramp_in == ramp_out == 0.0:  # a via point: cruise at the speed limit, nothing to ramp
            duration = float(np.max(distance / (self.limits.max_speed * ratio)))
        else:
            duration += 0.5 * (ramp_in + ramp_out) - ramp
        return Segment(start, end, t0, duration, ramp_in, ramp_out)
