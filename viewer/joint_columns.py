"""Runs of joint states packed as a few arrays for the trip to the sinks' process.

A JointStateEvent holds ~25 small arrays (the arm, the ghost, a 4x4 pose per object); the forwarder
sends ~40 of them a second, and pickling each one array by array cost the run's process more CPU
(and GIL) than the camera frames and Q-maps together. Packed, a batch of them is six arrays and a
tuple of names, whatever its length; the sinks in the child take them packed.
"""

from __future__ import annotations

from collections.abc import Iterable

from twin.events import Event, JointStateColumns, JointStateEvent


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

