"""The twin keeps pace with the real arm: a MuJoCo copy of the cell set to the measured joints.

Joint measurements reach the mirror either by polling (`read_joints`, called at `rate_hz` on the
mirror's own thread) or pushed by a driver that already polls the controller (`push(q, measured_at)`,
e.g. HRSSRobot's `on_joints`). Each one is written into the twin's MjData and forward kinematics runs,
so the viewer and the preview always start from where the real arm is. The mirror measures its lag
(measurement taken -> twin updated) and the tracking error (`deviation(q)`, by default the distance to
the commanded joints), and calls
`on_fault` once, with the reason, when the link fails, when no measurement arrives for
`stale_after_s` of the time the process ran (the watchdog: its own oversleep is not silence), or
when the arm diverges from its command for `divergence_s`: the caller stops the arm.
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
    rate_hz: float  # twin updates per second over the recent window
    lag_p50_ms: float
    lag_p99_ms: float
    tracking_error_deg: float  # largest |measured - commanded| in the recent window
    updates: int


class TwinMirror:
    """Mirror the arm's joints into `data` (the twin's MjData) at `arm_qpos_adr`."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, arm_qpos_adr: np.ndarray,
                 on_fault: Callable[[str], None], read_joints: Callable[[], np.ndarray] | None = None,
                 commanded: Callable[[], np.ndarray | None] | None = None,
                 deviation: Callable[[np.ndarray], float] | None = None, bus: EventBus | None = None,
                 rate_hz: float = 200.0, publish_hz: float = 30.0, divergence_deg: float = 5.0,
                 divergence_s: float = 0.25, stale_after_s: float = 0.2, window: int = 400) -> None:
        self._model, self._data, self._adr = model, data, np.asarray(arm_qpos_adr)
        self._on_fault, self._read, self._commanded, self._bus = on_fault, read_joints, commanded, bus
        self._deviation = deviation
        self._period, self._publish_period = 1.0 / rate_hz, 1.0 / publish_hz
        self._divergence, self._divergence_s = np.radians(divergence_deg), divergence_s
        self._stale_after_s = stale_after_s
        self._lags: deque[float] = deque(maxlen=window)
        self._stamps: deque[float] = deque(maxlen=window)
        self._errors: deque[float] = deque(maxlen=window)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._faulted = False
        self._diverged_since: float | None = None
        self._next_publish = 0.0
        self._last_measured_at = time.monotonic()
        self.updates = 0
        self.measured: np.ndarray | None = None

    def start(self) -> TwinMirror:
        """Poll `read_joints`, or, when measurements are pushed, watch that they keep coming."""
        self._last_measured_at = time.monotonic()
        target = self._poll if self._read is not None else self._watch
        self._thread = threading.Thread(target=target, name="twin-mirror", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    @property
    def faulted(self) -> bool:
        return self._faulted

    def push(self, q: np.ndarray, measured_at: float) -> None:
        """A measurement taken at `measured_at` (time.monotonic seconds)."""
        if self._stop.is_set():
            return
        self._update(np.asarray(q, dtype=float), measured_at)

    def _fault(self, reason: str) -> None:
        if not self._faulted:
            self._faulted = True
            self._stop.set()
            self._on_fault(reason)

    def _update(self, q: np.ndarray, measured_at: float) -> None:
        with self._lock:
            self._data.qpos[self._adr] = q
            mujoco.mj_kinematics(self._model, self._data)
            self.measured = q
            self._last_measured_at = measured_at
        updated = time.monotonic()
        commanded = self._commanded() if self._commanded is not None else None
        if self._deviation is not None:
            error = self._deviation(q)
        else:
            error = float(np.max(np.abs(q - commanded))) if commanded is not None else 0.0
        with self._lock:
            self._lags.append(updated - measured_at)
            self._stamps.append(updated)
            self._errors.append(error)
            self.updates += 1
        if error > self._divergence:
            self._diverged_since = self._diverged_since if self._diverged_since is not None else updated
            if updated - self._diverged_since > self._divergence_s:
                self._fault(f"real arm diverged from its command by {np.degrees(error):.1f} deg "
                            f"for {updated - self._diverged_since:.2f} s")
        else:
            self._diverged_since = None
        if self._bus is not None and updated >= self._next_publish:
            self._bus.publish(JointStateEvent(time=updated, measured=q.copy(),
                                              commanded=None if commanded is None else commanded.copy()))
            self._next_publish = updated + self._publish_period

    def _poll(self) -> None:
        next_tick = time.monotonic()
        while not self._stop.is_set():
            sent = time.monotonic()
            try:
                q = np.asarray(self._read(), dtype=float)
            except Exception as error:  # a dead link: stop everything, never mirror zeros
                self._fault(f"twin mirror lost the arm's joint state: {error}")
                return
            self._update(q, sent)
            next_tick = max(next_tick + self._period, time.monotonic() - self._period)
            self._stop.wait(max(0.0, next_tick - time.monotonic()))

    def _watch(self) -> None:
        """Fault when the link stays silent for `stale_after_s` of the time this thread was running.

        A tick that comes late means the process was not scheduled (the GIL held by an import, the
        CPU taken): the driver's poller could not deliver either, so that oversleep is not silence
        of the link, and it is taken off the reading's age until the next reading arrives."""
        tick = self._stale_after_s / 4
        newest, overslept, woke = self._last_measured_at, 0.0, time.monotonic()
        while not self._stop.wait(tick):
            now, measured_at = time.monotonic(), self._last_measured_at
            if measured_at != newest:
                newest, overslept = measured_at, 0.0
            overslept += max(0.0, now - woke - tick)
            woke = now
            age = now - measured_at
            if age - overslept > self._stale_after_s:
                self._fault(f"no joint state from the arm for {age:.2f} s (watchdog limit "
                            f"{self._stale_after_s} s)")
                return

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
