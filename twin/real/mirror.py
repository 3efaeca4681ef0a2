"""The twin keeps pace with the real arm: a MuJoCo copy of the cell set to the measured joints.

A background thread reads the arm's joints at `rate_hz` (>= 100 Hz), writes them into the twin's
MjData and runs forward kinematics, so the viewer and the preview always start from where the real
arm is. It measures the lag (request sent -> twin updated) and the tracking error against the
commanded joints, and calls `on_fault` once, with the reason, when the link fails or the arm diverges
from its command for longer than `divergence_s`: the caller stops the arm.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.events import EventBus, JointStateEvent


@dataclass(frozen=True)
class MirrorStats:
    rate_hz: float  # updates per second over the recent window
    lag_p50_ms: float
    lag_p99_ms: float
    tracking_error_deg: float  # largest |measured - commanded| in the recent window
    updates: int


class TwinMirror:
    """Mirror `read_joints()` into `data` (the twin's MjData) at `rate_hz` on its own thread."""

    def __init__(self, read_joints: Callable[[], np.ndarray], model: mujoco.MjModel, data: mujoco.MjData,
                 arm_qpos_adr: np.ndarray, on_fault: Callable[[str], None],
                 commanded: Callable[[], np.ndarray | None] | None = None, bus: EventBus | None = None,
                 rate_hz: float = 200.0, publish_hz: float = 30.0, divergence_deg: float = 5.0,
                 divergence_s: float = 0.25, window: int = 400) -> None:
        self._read, self._model, self._data = read_joints, model, data
        self._adr = np.asarray(arm_qpos_adr)
        self._on_fault, self._commanded, self._bus = on_fault, commanded, bus
        self._period, self._publish_period = 1.0 / rate_hz, 1.0 / publish_hz
        self._divergence = np.radians(divergence_deg)
        self._divergence_s = divergence_s
        self._lags: deque[float] = deque(maxlen=window)
        self._stamps: deque[float] = deque(maxlen=window)
        self._errors: deque[float] = deque(maxlen=window)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._faulted = False
        self.updates = 0
        self.measured: np.ndarray | None = None

    def start(self) -> TwinMirror:
        self._thread = threading.Thread(target=self._loop, name="twin-mirror", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _fault(self, reason: str) -> None:
        if not self._faulted:
            self._faulted = True
            self._on_fault(reason)

    def _loop(self) -> None:
        next_tick, next_publish, diverged_since = time.monotonic(), 0.0, None
        while not self._stop.is_set():
            sent = time.monotonic()
            try:
                q = np.asarray(self._read(), dtype=float)
            except Exception as error:  # a dead link: stop everything, never mirror zeros
                self._fault(f"twin mirror lost the arm's joint state: {error}")
                return
            with self._lock:
                self._data.qpos[self._adr] = q
                mujoco.mj_kinematics(self._model, self._data)
                self.measured = q
            updated = time.monotonic()
            commanded = self._commanded() if self._commanded is not None else None
            error = float(np.max(np.abs(q - commanded))) if commanded is not None else 0.0
            with self._lock:
                self._lags.append(updated - sent)
                self._stamps.append(updated)
                self._errors.append(error)
                self.updates += 1
            if error > self._divergence:
                diverged_since = diverged_since if diverged_since is not None else updated
                if updated - diverged_since > self._divergence_s:
                    self._fault(f"real arm diverged from its command by {np.degrees(error):.1f} deg "
                                f"for {updated - diverged_since:.2f} s")
                    return
            else:
                diverged_since = None
            if self._bus is not None and updated >= next_publish:
                self._bus.publish(JointStateEvent(time=updated, measured=q.copy(),
                                                  commanded=None if commanded is None else commanded.copy()))
                next_publish = updated + self._publish_period
            next_tick += self._period
            self._stop.wait(max(0.0, next_tick - time.monotonic()))
            next_tick = max(next_tick, time.monotonic() - self._period)  # never try to catch up a backlog

    def stats(self) -> MirrorStats:
        with self._lock:
            lags, stamps, errors = np.array(self._lags), np.array(self._stamps), np.array(self._errors)
        if len(stamps) < 2:
            return MirrorStats(0.0, float("nan"), float("nan"), 0.0, self.updates)
        return MirrorStats(
            rate_hz=(len(stamps) - 1) / (stamps[-1] - stamps[0]),
            lag_p50_ms=float(np.percentile(lags, 50) * 1000),
            lag_p99_ms=float(np.percentile(lags, 99) * 1000),
            tracking_error_deg=float(np.degrees(errors.max())),
            updates=self.updates,
        )
