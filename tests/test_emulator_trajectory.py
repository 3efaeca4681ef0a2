"""The emulated controller's motion generator: time-optimal synchronised PTP profiles within every
joint's speed and acceleration limits, override as time scaling, a bounded motion register."""

import numpy as np
import pytest

from twin.real.emulator.trajectory import ArmLimits, MotionQueue, Segment, ptp_timing
from twin.real.hrss_protocol import MotionRequest

LIMITS = ArmLimits.from_speeds_deg((360.0, 288.0, 420.0, 444.0, 450.0, 720.0), accel_time_s=0.3)


def sampled_profile(segment: Segment, dt: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(segment.t0, segment.t0 + segment.duration + dt, dt)
    q = np.array([segment.position(x) for x in t])
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return q, v, a


@pytest.mark.parametrize(
    "move_deg", [(90, 0, 0, 0, 0, 0), (5, -3, 2, 0, 1, 0), (30, 80, -40, 120, 10, 300), (0, 0, 0, 0, 0, 1)]
)
def test_ptp_profile_is_synchronised_within_limits_and_time_optimal(move_deg):
    distance = np.radians(np.abs(move_deg))
    duration, ramp = ptp_timing(distance, LIMITS.max_speed, LIMITS.max_accel)
    segment = Segment(np.zeros(6), np.radians(move_deg), 0.0, duration, ramp, ramp)
    q, v, a = sampled_profile(segment)
    np.testing.assert_allclose(q[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(segment.position(duration), np.radians(move_deg), atol=1e-12)
    peak_v = np.max(np.abs(v), axis=0)
    peak_a = np.max(np.abs(a[5:-5]), axis=0)  # away from the finite-difference kinks
    assert np.all(peak_v <= LIMITS.max_speed * 1.001)
    assert np.all(peak_a <= LIMITS.max_accel * 1.01)
    # Time-optimal: some joint runs at its speed or its acceleration limit.
    assert np.max(np.maximum(peak_v / LIMITS.max_speed, peak_a / LIMITS.max_accel)) > 0.97


def test_override_scales_time_and_speed_ratio_slows_ptp():
    queue = MotionQueue(LIMITS)
    request = MotionRequest("ptp", (60.0, 0, 0, 0, 0, 0))
    full = queue._plan(request, np.zeros(6), 0.0).duration
    queue.override_pct = 25
    assert queue._plan(request, np.zeros(6), 0.0).duration == pytest.approx(4 * full)
    queue.override_pct = 100
    half = MotionRequest("ptp", (60.0, 0, 0, 0, 0, 0), ratio_pct=50)
    assert queue._plan(half, np.zeros(6), 0.0).duration > 1.4 * full
    spline = MotionRequest("spline", (1.0, 0, 0, 0, 0, 0), time_s=0.2)
    queue.override_pct = 50
    assert queue._plan(spline, np.zeros(6), 0.0).duration == pytest.approx(0.4)


def test_queue_runs_requests_back_to_back_and_holds_the_last():
    queue = MotionQueue(LIMITS)
    start = np.zeros(6)
    queue.push(MotionRequest("spline", (10.0, 0, 0, 0, 0, 0), time_s=0.1))
    queue.push(MotionRequest("spline", (10.0, 20.0, 0, 0, 0, 0), time_s=0.1))
    np.testing.assert_allclose(queue.setpoint(0.0, start), start)  # the first request starts now
    np.testing.assert_allclose(queue.setpoint(0.05, start), np.radians([5, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(queue.setpoint(0.15, start), np.radians([10, 10, 0, 0, 0, 0]))
    np.testing.assert_allclose(queue.setpoint(0.5, start), np.radians([10, 20, 0, 0, 0, 0]))
    assert not queue.busy and queue.finished_at == pytest.approx(0.2)


def test_abort_holds_where_the_arm_is_and_register_is_bounded():
    queue = MotionQueue(LIMITS, capacity=3)
    for _ in range(3):
        assert queue.push(MotionRequest("spline", (10.0, 0, 0, 0, 0, 0), time_s=1.0))
    assert not queue.push(MotionRequest("spline", (10.0, 0, 0, 0, 0, 0), time_s=1.0))
    queue.setpoint(0.0, np.zeros(6))
    here = np.radians([2.0, 0, 0, 0, 0, 0])
    queue.abort(here)
    assert not queue.busy
    np.testing.assert_allclose(queue.setpoint(5.0, here), here)


def test_spline_times_from_the_stream_start_when_so_assumed():
    queue = MotionQueue(LIMITS, spline_time_is_segment=False)
    start = np.zeros(6)
    queue.push(MotionRequest("spline", (10.0, 0, 0, 0, 0, 0), time_s=0.1))
    queue.push(MotionRequest("spline", (20.0, 0, 0, 0, 0, 0), time_s=0.3))  # 0.2 s after the first
    queue.setpoint(0.0, start)
    np.testing.assert_allclose(queue.setpoint(0.2, start), np.radians([15, 0, 0, 0, 0, 0]))
    queue.setpoint(1.0, start)
    assert queue.finished_at == pytest.approx(0.3)
    queue.push(MotionRequest("spline", (30.0, 0, 0, 0, 0, 0), time_s=0.1))  # a new stream
    queue.setpoint(1.0, start)
    np.testing.assert_allclose(queue.setpoint(1.05, start), np.radians([25, 0, 0, 0, 0, 0]))


def test_smoothed_ptps_blend_without_stopping_at_the_via_points():
    def run(smoothing: bool) -> tuple[float, float]:
        """(total time, slowest joint-1 speed within 1 deg of the via point at 20 deg)."""
        queue = MotionQueue(LIMITS)
        for target in (20.0, 40.0, 60.0):
            queue.push(MotionRequest("ptp", (target, 0, 0, 0, 0, 0), smoothing=smoothing))
        t, dt, here = 0.0, 1e-3, np.zeros(6)
        speeds_near_via = []
        while queue.busy or t == 0.0:
            new = queue.setpoint(t, here)
            if abs(np.degrees(new[0]) - 20.0) < 1.0:
                speeds_near_via.append(abs(new[0] - here[0]) / dt)
            here, t = new, t + dt
        return t, min(speeds_near_via)

    stop_and_go, via_speed_stopping = run(smoothing=False)
    blended, via_speed_blended = run(smoothing=True)
    assert blended < 0.7 * stop_and_go
    assert via_speed_stopping < 0.5 < 2.0 < via_speed_blended  # rad/s
