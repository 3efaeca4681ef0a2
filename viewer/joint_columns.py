"""Runs of joint states packed as a few arrays for the trip to the sinks' process.

A JointStateEvent holds ~25 small arrays (the arm, the ghost, a 4x4 pose per object); the forwarder
sends ~40 of them a second, and pickling each one array by array cost the run's process more CPU
(and GIL) than the camera frames and Q-maps together. Packed, a batch of them is six arrays and a
tuple of names, whatever its length; the child unpacks them into the same events.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from twin.events import Event, JointStateEvent


@dataclass(frozen=True)
class JointStateColumns:
    """Consecutive joint states with the same fields present and the same objects."""

    times: np.ndarray  # (n,) seconds
    measured: np.ndarray  # (n, 6) radians
    commanded: np.ndarray | None  # (n, 6) radians, or None when no state had a ghost
    gripper_widths: np.ndarray | None  # (n,) metres, or None
    object_names: tuple[str, ...]
    object_poses: np.ndarray  # (n, objects, 4, 4)

    @classmethod
    def pack(cls, states: list[JointStateEvent]) -> JointStateColumns:
        """`states` must share a layout (see `layout`)."""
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

    def unpack(self) -> list[JointStateEvent]:
        return [
            JointStateEvent(
                time=float(self.times[i]),
                measured=self.measured[i],
                commanded=None if self.commanded is None else self.commanded[i],
                gripper_width=None if self.gripper_widths is None else float(self.gripper_widths[i]),
                object_poses=dict(zip(self.object_names, self.object_poses[i], strict=True)),
            )
            for i in range(len(self.times))
        ]


def layout(state: JointStateEvent) -> tuple:
    """What must be equal for two joint states to share one JointStateColumns."""
    return state.commanded is None, state.gripper_width is None, tuple(state.object_poses)


def pack_joint_states(events: Iterable[Event]) -> list[Event | JointStateColumns]:
    """`events` in order, each run of joint states of one layout replaced by its columns."""
    packed: list[Event | JointStateColumns] = []
    run: list[JointStateEvent] = []
    for event in events:
        if isinstance(event, JointStateEvent) and (not run or layout(run[0]) == layout(event)):
            run.append(event)
            continue
        if run:
            packed.append(JointStateColumns.pack(run))
            run = []
        if isinstance(event, JointStateEvent):
            run.append(event)
        else:
            packed.append(event)
    if run:
        packed.append(JointStateColumns.pack(run))
    return packed


def unpack_joint_states(items: Iterable[Event | JointStateColumns]) -> list[Event]:
    """The inverse of pack_joint_states."""
    events: list[Event] = []
    for item in items:
        if isinstance(item, JointStateColumns):
            events.extend(item.unpack())
        else:
            events.append(item)
    return events
