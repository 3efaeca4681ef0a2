"""Events the runtime loop publishes, and a bus that never blocks the loop.

Viewers and recorders subscribe with a bounded queue each. When a subscriber falls behind, its
oldest events are dropped, so a slow browser or disk can never slow the arm or the trainer.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field

import numpy as np

from twin.types import Heightmaps, Outcome, Primitive, RGBDFrame


@dataclass
class ObservationEvent:
    step: int
    episode: int
    frame: RGBDFrame
    heightmaps: Heightmaps
    camera_pose: np.ndarray  # 4x4 camera-to-Base


@dataclass
class DecisionEvent:
    step: int
    episode: int
    primitive: Primitive
    q_value: float
    q_maps: dict[str, np.ndarray] = field(default_factory=dict)  # kind -> (R, H, W) scores
    masks: dict[str, np.ndarray] = field(default_factory=dict)  # kind -> (H, W) bool
    epsilon: float = 0.0
    explored: bool = False


@dataclass
class OutcomeEvent:
    step: int
    episode: int
    outcome: Outcome
    rolling_grasp_success: float | None = None
    loss: float | None = None


# Joint states per simulated second that a recording keeps (viewer.rerun_recorder): smooth enough
# played back at the sim's own speed. A run that only records publishes no more than that.
RECORDED_STATE_HZ = 25.0


@dataclass
class JointStateEvent:
    time: float
    measured: np.ndarray  # (6,) radians
    commanded: np.ndarray | None = None  # (6,) radians, the ghost
    gripper_width: float | None = None
    object_poses: dict[str, np.ndarray] = field(default_factory=dict)  # name -> 4x4 in Base frame


@dataclass(frozen=True)
class JointStateColumns:
    """Consecutive joint states with the same fields present and the same objects, as a few arrays.

    A run that only records gets its arm's states this way, a batch per motion (twin.sim.arm): one
    event and one write into the sinks' ring for many states instead of one each. The forwarder
    packs runs of single states the same way for their trip to the sinks' process
    (viewer.joint_columns)."""

    times: np.ndarray  # (n,) seconds
    measured: np.ndarray  # (n, 6) radians
    commanded: np.ndarray | None  # (n, 6) radians, or None when no state had a ghost
    gripper_widths: np.ndarray | None  # (n,) metres, or None
    object_names: tuple[str, ...]
    object_poses: np.ndarray  # (n, objects, 4, 4)

    @classmethod
    def pack(cls, states: list[JointStateEvent]) -> JointStateColumns:
        """`states` must share a layout (see viewer.joint_columns.layout)."""
        first = states[0]
        names = tuple(first.object_poses)
        return cls(
            times=np.array([state.time for state in states], dtype=float),
            measured=np.stack([state.measured for state in states]),
            commanded=None if first.commanded is None else np.stack([state.commanded for state in states]),
            gripper_widths=(None if first.gripper_width is None
                            else np.array([state.gripper_width for state in states], dtype=float)),
            object_names=names,
            object_poses=np.stack([np.stack([state.object_poses[name] for name in names])
                                   if names else np.zeros((0, 4, 4)) for state in states]),
        )

    def state(self, i: int) -> JointStateEvent:
        """The `i`-th state (negative counts from the end, as in a list)."""
        return JointStateEvent(
            time=float(self.times[i]),
            measured=self.measured[i],
            commanded=None if self.commanded is None else self.commanded[i],
            gripper_width=None if self.gripper_widths is None else float(self.gripper_widths[i]),
            object_poses=dict(zip(self.object_names, self.object_poses[i], strict=True)),
        )

    def unpack(self) -> list[JointStateEvent]:
        return [self.state(i) for i in range(len(self.times))]

    def select(self, rows: list[int] | np.ndarray) -> JointStateColumns:
        """The states at `rows`, still packed."""
        return JointStateColumns(
            times=self.times[rows], measured=self.measured[rows],
            commanded=None if self.commanded is None else self.commanded[rows],
            gripper_widths=None if self.gripper_widths is None else self.gripper_widths[rows],
            object_names=self.object_names, object_poses=self.object_poses[rows],
        )


@dataclass
class EpisodeEvent:
    episode: int
    completed: bool
    actions: int
    reason: str


Event = ObservationEvent | DecisionEvent | OutcomeEvent | JointStateEvent | JointStateColumns | EpisodeEvent


class Subscription:
    """A bounded queue of events for one consumer; the newest events win when it overflows."""

    def __init__(self, maxsize: int) -> None:
        self._queue: queue.Queue[Event] = queue.Queue(maxsize=maxsize)
        self.dropped = 0

    def offer(self, event: Event) -> None:
        while True:
            try:
                self._queue.put_nowait(event)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def get(self, timeout: float | None = None) -> Event | None:
        """The next event, or None after `timeout` seconds without one."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None


class EventBus:
    """Fan-out of events to subscribers; `publish` costs a few microseconds and never waits."""

    def __init__(self) -> None:
        self._subscriptions: list[Subscription] = []
        self._lock = threading.Lock()

    def subscribe(self, maxsize: int = 64) -> Subscription:
        return self.attach(Subscription(maxsize))

    def attach(self, subscription: Subscription) -> Subscription:
        """Subscribe `subscription` (a Subscription whose `offer` does more than queue)."""
        with self._lock:
            self._subscriptions.append(subscription)
        return subscription

    def unsubscribe(self, subscription: Subscription) -> None:
        with self._lock:
            self._subscriptions.remove(subscription)

    def publish(self, event: Event) -> None:
        with self._lock:
            subscriptions = list(self._subscriptions)
        for subscription in subscriptions:
            subscription.offer(event)
