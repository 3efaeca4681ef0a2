"""The joint states' shared-memory ring (viewer.joint_ring): what the run's side writes, the sinks'
side reads back whole and in order; a reader a lap behind loses the oldest, never sees a torn slot;
a state stamped with a model the reader does not have yet waits for it."""

from __future__ import annotations

import numpy as np
import pytest

from twin.events import JointStateColumns, JointStateEvent
from viewer.joint_ring import MAX_OBJECTS, SLOTS, JointStateReader, JointStateRing


def _state(i: int, objects: int = 3, ghost: bool = True) -> JointStateEvent:
    poses = {f"obj_{k:02d}": np.eye(4) + i + k for k in range(objects)}
    return JointStateEvent(time=i / 50, measured=np.full(6, i, float),
                           commanded=np.full(6, -i, float) if ghost else None,
                           gripper_width=0.001 * i if ghost else None, object_poses=poses)


def _read(reader: JointStateReader, **limits: int) -> list[JointStateEvent]:
    return [state for run in reader.read(**limits) for state in run.unpack()]


def _pair() -> tuple[JointStateRing, JointStateReader]:
    ring = JointStateRing.create()
    return ring, JointStateReader(JointStateRing(ring.fileno))  # a second mapping, as in the child


@pytest.mark.parametrize("batched", [False, True])
def test_states_come_back_whole_and_in_order_across_scenes_and_fields(batched: bool) -> None:
    """One at a time, or in batches (JointStateColumns) of the states that share a layout."""
    ring, reader = _pair()
    written = [_state(0), _state(1), _state(2, objects=5), _state(3, objects=0, ghost=False), _state(4)]
    if batched:
        for run in ([0, 1], [2], [3], [4]):
            assert ring.write(JointStateColumns.pack([written[i] for i in run]), stamp=0)
    else:
        for state in written:
            assert ring.write(state, stamp=0)
    runs = reader.read()
    assert [len(run.times) for run in runs] == [2, 1, 1, 1]  # one event per run of one layout
    read = [state for run in runs for state in run.unpack()]
    assert [s.time for s in read] == [s.time for s in written]
    for got, sent in zip(read, written, strict=True):
        np.testing.assert_array_equal(got.measured, sent.measured)
        assert (got.commanded is None) == (sent.commanded is None)
        if sent.commanded is not None:
            np.testing.assert_array_equal(got.commanded, sent.commanded)
            assert got.gripper_width == sent.gripper_width
        assert list(got.object_poses) == list(sent.object_poses)
        for name, pose in sent.object_poses.items():
            np.testing.assert_array_equal(got.object_poses[name], pose)
    assert _read(reader) == [] and reader.lost == 0


def test_a_reader_a_lap_behind_loses_the_oldest_states_only() -> None:
    ring, reader = _pair()
    for i in range(SLOTS + 100):
        ring.write(_state(i), stamp=0)
    read = _read(reader)
    assert reader.lost >= 100 and len(read) + reader.lost == SLOTS + 100
    assert [s.time for s in read] == [i / 50 for i in range(SLOTS + 100 - len(read), SLOTS + 100)]


def test_a_batch_across_the_end_of_the_ring_comes_back_whole() -> None:
    ring, reader = _pair()
    for i in range(SLOTS - 3):
        ring.write(_state(i), stamp=0)
    assert len(_read(reader)) == SLOTS - 3
    assert ring.write(JointStateColumns.pack([_state(i) for i in range(SLOTS - 3, SLOTS + 5)]), stamp=0)
    read = _read(reader)
    assert [s.time for s in read] == [i / 50 for i in range(SLOTS - 3, SLOTS + 5)] and reader.lost == 0
    np.testing.assert_array_equal(read[-1].object_poses["obj_02"], _state(SLOTS + 4).object_poses["obj_02"])


def test_reading_up_to_a_mark_and_holding_states_of_a_model_not_yet_received() -> None:
    ring, reader = _pair()
    for i in range(4):
        ring.write(_state(i), stamp=0)
    assert [s.time for s in _read(reader, up_to=2)] == [0.0, 0.02]
    ring.write(_state(4), stamp=1)  # after the first model sent since the start
    assert [s.time for s in _read(reader, max_stamp=0)] == [0.04, 0.06]
    assert _read(reader, max_stamp=0) == []
    assert [s.time for s in _read(reader, max_stamp=1)] == [0.08]


def test_a_state_that_does_not_fit_a_slot_is_refused_and_a_closed_ring_takes_writes_quietly() -> None:
    ring, reader = _pair()
    assert not ring.write(_state(0, objects=MAX_OBJECTS + 1), stamp=0)
    assert ring.written == 0
    ring.close()
    assert ring.write(_state(1), stamp=0)  # a publisher racing with the viewer's close
