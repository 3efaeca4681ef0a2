"""Joint states packed for the viewer's channel come back as the same events, in the same order."""

from __future__ import annotations

import pickle

import numpy as np

from twin.events import EpisodeEvent, JointStateColumns, JointStateEvent
from viewer.joint_columns import pack_joint_states


def _state(t: float, objects: tuple[str, ...] = ("a", "b"), ghost: bool = True) -> JointStateEvent:
    rng = np.random.default_rng(int(t * 1000))
    return JointStateEvent(time=t, measured=rng.normal(size=6),
                           commanded=rng.normal(size=6) if ghost else None,
                           gripper_width=0.01 * t if ghost else None,
                           object_poses={name: rng.normal(size=(4, 4)) for name in objects})


def _same(a, b) -> bool:
    if type(a) is not type(b):
        return False
    if not isinstance(a, JointStateEvent):
        return a == b
    return (a.time == b.time and np.array_equal(a.measured, b.measured)
            and (a.commanded is None) == (b.commanded is None)
            and (a.commanded is None or np.array_equal(a.commanded, b.commanded))
            and a.gripper_width == b.gripper_width and list(a.object_poses) == list(b.object_poses)
            and all(np.array_equal(a.object_poses[k], b.object_poses[k]) for k in a.object_poses))


def test_runs_of_joint_states_pack_into_few_arrays_and_unpack_unchanged_in_order():
    episode = EpisodeEvent(0, True, 3, "cleared")
    events = [_state(0.1), _state(0.2), _state(0.3), episode, _state(0.4),
              _state(0.5, objects=("a",)),  # an object binned: a new layout starts a new run
              _state(0.6, ghost=False), _state(0.7, objects=())]
    packed = pack_joint_states(events)
    assert [type(p).__name__ for p in packed] == ["JointStateColumns", "EpisodeEvent", "JointStateColumns",
                                                   "JointStateColumns", "JointStateColumns",
                                                   "JointStateColumns"]
    assert packed[0].object_poses.shape == (3, 2, 4, 4) and packed[0].measured.shape == (3, 6)
    assert packed[-1].object_poses.shape == (1, 0, 4, 4)
    travelled = pickle.loads(pickle.dumps(packed, protocol=5))
    back = [state for item in travelled
            for state in (item.unpack() if isinstance(item, JointStateColumns) else [item])]
    assert len(back) == len(events)
    assert all(_same(a, b) for a, b in zip(events, back, strict=True))


def test_a_packed_run_pickles_to_a_handful_of_arrays_whatever_its_length():
    arrays = []
    pickle.dumps(JointStateColumns.pack([_state(t / 10) for t in range(1, 9)]), protocol=5,
                 buffer_callback=lambda buffer: arrays.append(buffer) or False)
    assert len(arrays) == 5  # times, measured, commanded, widths, poses: not ~25 per state
