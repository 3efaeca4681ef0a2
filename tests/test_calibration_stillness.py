"""Stillness detection: no sample while the arm moves or rings, noise alone is not motion."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.stillness import NotStillError, StillnessDetector, wait_until_still


class _SimulatedTime:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += seconds


class _RingingArm:
    """Joints that ring after a move: a decaying oscillation of `amplitude_deg`, plus encoder noise."""

    def __init__(self, clock: _SimulatedTime, amplitude_deg: float, decay_s: float, noise_deg: float) -> None:
        self.clock, self.amplitude, self.decay, self.noise = clock, amplitude_deg, decay_s, noise_deg
        self.rng = np.random.default_rng(0)
        self.rest = np.radians([10.0, -20.0, 30.0, 0.0, -60.0, 5.0])

    def offset_deg(self, t: float) -> float:
        return self.amplitude * np.exp(-t / self.decay) * np.cos(2 * np.pi * 4.0 * t)

    def joint_positions(self) -> np.ndarray:
        noise = self.rng.normal(0.0, self.noise, 6)
        return self.rest + np.radians(self.offset_deg(self.clock.t) + noise)


def test_waits_until_the_ringing_has_died_down() -> None:
    clock = _SimulatedTime()
    arm = _RingingArm(clock, amplitude_deg=0.5, decay_s=0.2, noise_deg=0.002)
    detector = StillnessDetector(window_s=0.3, tolerance_rad=np.radians(0.02))
    joints = wait_until_still(arm, clock, detector)
    # Still means: nothing left over the whole window that precedes the sample.
    assert abs(arm.offset_deg(clock.t - detector.window_s)) < 0.02
    assert clock.t > 0.3  # it did not sample during the first, largest swings
    assert np.degrees(np.abs(joints - arm.rest)).max() < 0.01


def test_encoder_noise_alone_is_still() -> None:
    clock = _SimulatedTime()
    arm = _RingingArm(clock, amplitude_deg=0.0, decay_s=1.0, noise_deg=0.003)
    wait_until_still(arm, clock, StillnessDetector(window_s=0.2))
    assert clock.t == pytest.approx(0.2, abs=0.02)


def test_an_arm_that_keeps_moving_times_out_with_the_reason() -> None:
    clock = _SimulatedTime()
    arm = _RingingArm(clock, amplitude_deg=1.0, decay_s=1e9, noise_deg=0.0)
    with pytest.raises(NotStillError, match="not still after 1.0 s"):
        wait_until_still(arm, clock, timeout_s=1.0)


def test_a_slow_drift_is_motion() -> None:
    detector = StillnessDetector(window_s=0.3, tolerance_rad=np.radians(0.02))
    drifting = [detector.update(t, np.full(6, np.radians(0.2) * t)) for t in np.arange(0.0, 2.0, 0.01)]
    assert not any(drifting)
    detector.reset()
    steady = [detector.update(t, np.zeros(6)) for t in np.arange(0.0, 0.5, 0.01)]
    assert not any(steady[:30]) and all(steady[31:])
