"""The twin mirror follows the measured joints at >= 100 Hz, and a dead link or a diverging arm
stops it with a reason instead of mirroring zeros."""

import sys
import threading
import time

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.real.mirror import TwinMirror
from twin.sim.world import SimWorld


@pytest.fixture(scope="module")
def world():
    return SimWorld(load_cell_config(), seed=0)


class _Arm:
    """Joints that sweep J1 over time; `fail` makes the next read raise like a dead link."""

    def __init__(self):
        self.start, self.fail = time.monotonic(), False
        self.last_read: np.ndarray | None = None

    def read(self) -> np.ndarray:
        if self.fail:
            raise ConnectionError("controller stopped answering")
        self.last_read = np.array([0.3 * np.sin(time.monotonic() - self.start), 0.1, 0.2, 0.0, -1.2, 0.0])
        return self.last_read


def _mirror(world, arm, faults, **kwargs):
    return TwinMirror(world.model, world.data, world.arm_qpos_adr, faults.append, read_joints=arm.read,
                      **kwargs)


def test_follows_the_arm_at_over_100_hz_with_small_lag(world):
    arm, faults = _Arm(), []
    mirror = _mirror(world, arm, faults, rate_hz=200).start()
    time.sleep(0.6)
    mirror.stop()
    stats = mirror.stats()
    assert faults == []
    assert stats.rate_hz >= 100
    assert stats.lag_p99_ms < 20
    np.testing.assert_allclose(world.data.qpos[world.arm_qpos_adr][1:], [0.1, 0.2, 0.0, -1.2, 0.0])
    assert world.data.qpos[world.arm_qpos_adr][0] == mirror.measured[0]


def test_a_dead_link_faults_once_and_keeps_the_last_real_joints(world):
    arm, faults = _Arm(), []
    mirror = _mirror(world, arm, faults).start()
    time.sleep(0.1)
    arm.fail = True  # the mirror may still be applying the read it took just before
    deadline = time.monotonic() + 1.0
    while not faults and time.monotonic() < deadline:
        time.sleep(0.005)
    mirror.stop()
    assert len(faults) == 1 and "controller stopped answering" in faults[0]
    np.testing.assert_allclose(world.data.qpos[world.arm_qpos_adr], arm.last_read)
    assert np.any(world.data.qpos[world.arm_qpos_adr] != 0)


def test_divergence_from_the_command_beyond_the_threshold_faults(world):
    arm, faults = _Arm(), []
    commanded = {"q": None}
    mirror = _mirror(world, arm, faults, commanded=lambda: commanded["q"], divergence_deg=5.0,
                     divergence_s=0.1).start()
    time.sleep(0.1)
    commanded["q"] = mirror.measured + np.radians([0, 0, 0, 0, 0, 2.0])  # 2 deg: tolerated
    time.sleep(0.3)
    assert faults == []
    commanded["q"] = mirror.measured + np.radians([0, 0, 0, 0, 0, 20.0])
    done = threading.Event()
    deadline = time.monotonic() + 1.0
    while not faults and time.monotonic() < deadline:
        done.wait(0.005)
    mirror.stop()
    assert len(faults) == 1 and "diverged" in faults[0]


def test_pushed_measurements_are_mirrored_and_their_absence_trips_the_watchdog(world):
    faults = []
    mirror = TwinMirror(world.model, world.data, world.arm_qpos_adr, faults.append, stale_after_s=0.1).start()
    q = np.array([0.2, -0.1, 0.3, 0.0, -1.0, 0.5])
    for _ in range(10):
        mirror.push(q, time.monotonic())
        time.sleep(0.02)
    np.testing.assert_allclose(world.data.qpos[world.arm_qpos_adr], q)
    assert faults == []
    time.sleep(0.3)  # the driver stops pushing
    mirror.stop()
    assert len(faults) == 1 and "watchdog" in faults[0]


def _hold_the_gil(seconds: float) -> None:
    """What importing torch does to the other threads: this one keeps the GIL for `seconds`."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(4 * seconds)  # a thread waiting for the GIL asks for it only after this
    try:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass
    finally:
        sys.setswitchinterval(interval)


def test_a_stalled_process_is_not_a_silent_link_but_silence_after_the_stall_trips(world):
    faults = []
    mirror = TwinMirror(world.model, world.data, world.arm_qpos_adr, faults.append, stale_after_s=0.1).start()
    q, pushing, scheduled = np.zeros(6), threading.Event(), threading.Event()
    pushing.set()
    scheduled.set()

    def driver() -> None:  # a healthy link: a reading every 5 ms whenever the process runs
        while pushing.is_set():
            scheduled.wait()
            mirror.push(q, time.monotonic())
            time.sleep(0.005)

    thread = threading.Thread(target=driver)
    thread.start()
    time.sleep(0.1)
    scheduled.clear()
    _hold_the_gil(0.5)  # five times the watchdog's limit
    time.sleep(0.02)  # the driver's first reading after the stall is a round trip away
    scheduled.set()
    time.sleep(0.1)
    faults_during_the_stall = list(faults)
    pushing.clear()
    thread.join()
    time.sleep(0.3)  # the link falls silent
    mirror.stop()
    assert faults_during_the_stall == []
    assert len(faults) == 1 and "watchdog" in faults[0]
