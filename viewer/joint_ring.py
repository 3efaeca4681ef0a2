"""Joint states to the sinks' process through shared memory, with no other thread of the run's involved.

The arm publishes a JointStateEvent up to 45 times a second while a viewer is open (while only
recording, 25 per simulated second in batches: JointStateColumns, written here in one go). Shipped
by the forwarder thread, each batch woke that thread and took the GIL from the loop: at 40 sends a
second ~14 ms CPU per action and ~+10 % wall per action (whole runs compared, watched). Here the
publishing thread writes each state into the next slot of a ring in shared memory (a few numpy
copies) and the sinks' process reads the new slots when it likes. A reader that falls a whole ring
behind loses the oldest states, never blocks the writer.

A slot holds the time, the measured and commanded joints (NaN: no ghost), the gripper width (NaN:
none), up to MAX_OBJECTS object poses, the number of the names table entry that names them, and a
`stamp` the writer's caller chooses (the sinks' process uses it to hold back states of a scene whose
model has not reached it yet). The header holds how many slots were ever written; a slot is complete
before the count that includes it is stored (x86 keeps stores in order), and a reader that finds the
count moved a lap past a slot while it copied drops that slot.
"""

from __future__ import annotations

import mmap
import os
import threading

import numpy as np

from twin.events import JointStateColumns, JointStateEvent

SLOTS = 1024  # ~23 s of states at 45 Hz: the reader looks at least every CHECK_S
MAX_OBJECTS = 32  # more objects than this and a state goes the forwarder's way
NAME_TABLE = 16  # object-name lists in use at once (a new one per scene)
NAME_BYTES = 2048
HEADER_BYTES = 64

SLOT = np.dtype([
    ("time", "f8"), ("stamp", "i8"), ("names", "i8"), ("objects", "i8"),
    ("measured", "f8", 6), ("commanded", "f8", 6), ("gripper_width", "f8"),
    ("poses", "f8", (MAX_OBJECTS, 4, 4)),
])
NAMES = np.dtype([("number", "i8"), ("length", "i8"), ("text", "u1", NAME_BYTES)])
RING_BYTES = HEADER_BYTES + SLOTS * SLOT.itemsize + NAME_TABLE * NAMES.itemsize


class JointStateRing:
    """The shared memory, mapped by both processes; `write` on the run's side (any threads, one at a
    time), a JointStateReader on the other."""

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._map = mmap.mmap(fd, RING_BYTES, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE)
        self.count = np.frombuffer(self._map, np.int64, 1, 0)
        self.slots = np.frombuffer(self._map, SLOT, SLOTS, HEADER_BYTES)
        self.names = np.frombuffer(self._map, NAMES, NAME_TABLE, HEADER_BYTES + SLOTS * SLOT.itemsize)
        self._lock = threading.Lock()
        self._closed = False
        self._names_number = -1
        self._last_names: tuple[str, ...] | None = None

    @classmethod
    def create(cls) -> JointStateRing:
        fd = os.memfd_create("twin-joint-states")
        os.ftruncate(fd, RING_BYTES)
        return cls(fd)

    @property
    def fileno(self) -> int:
        return self._fd

    @property
    def written(self) -> int:
        """How many states were ever written."""
        return int(self.count[0])

    def write(self, state: JointStateEvent | JointStateColumns, stamp: int) -> bool:
        """Put `state` (one, or a batch of consecutive ones) in the next slots; False (nothing
        written) when it does not fit."""
        batch = state if isinstance(state, JointStateColumns) else None
        names = batch.object_names if batch is not None else tuple(state.object_poses)
        if (len(names) > MAX_OBJECTS or len(encoded := "\0".join(names).encode()) > NAME_BYTES
                or (batch is not None and len(batch.times) > SLOTS)):
            return False
        with self._lock:
            if self._closed:  # the run is closing its viewer: nobody reads any more
                return True
            if names != self._last_names:
                self._names_number += 1
                entry = self.names[self._names_number % NAME_TABLE]
                entry["text"][:len(encoded)] = np.frombuffer(encoded, np.uint8)
                entry["length"] = len(encoded)
                entry["number"] = self._names_number
                self._last_names = names
            written = int(self.count[0])
            if batch is not None:
                self._write_batch(batch, written, stamp)
                self.count[0] = written + len(batch.times)
                return True
            slot = self.slots[written % SLOTS]
            slot["time"] = state.time
            slot["stamp"] = stamp
            slot["names"] = self._names_number
            slot["objects"] = len(names)
            slot["measured"] = state.measured
            slot["commanded"] = np.nan if state.commanded is None else state.commanded
            slot["gripper_width"] = np.nan if state.gripper_width is None else state.gripper_width
            if names:
                np.stack(list(state.object_poses.values()), out=slot["poses"][:len(names)])
            self.count[0] = written + 1
        return True

    def _write_batch(self, batch: JointStateColumns, written: int, stamp: int) -> None:
        """Fill the slots after the first `written` with `batch`, a field at a time (under the lock)."""
        rows = (written + np.arange(len(batch.times))) % SLOTS
        slots = self.slots
        slots["time"][rows] = batch.times
        slots["stamp"][rows] = stamp
        slots["names"][rows] = self._names_number
        slots["objects"][rows] = len(batch.object_names)
        slots["measured"][rows] = batch.measured
        slots["commanded"][rows] = np.nan if batch.commanded is None else batch.commanded
        slots["gripper_width"][rows] = np.nan if batch.gripper_widths is None else batch.gripper_widths
        slots["poses"][rows, :len(batch.object_names)] = batch.object_poses

    def close(self) -> None:
        """Unmap and close; a `write` racing with this (another thread publishing) writes nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            del self.count, self.slots, self.names  # views of the map: it cannot close while they live
            self._map.close()
            os.close(self._fd)


class JointStateReader:
    """The sinks' process's side: the states written since the last read, in order."""

    def __init__(self, ring: JointStateRing) -> None:
        self._ring = ring
        self.position = 0  # the next slot to read
        self.lost = 0  # states overwritten before they were read

    def read(self, up_to: int | None = None, max_stamp: int | None = None) -> list[JointStateColumns]:
        """The states from `position` up to slot `up_to` (default: all written), stopping before the
        first one stamped above `max_stamp` (it is read later), as runs that share a layout (the
        sinks take them whole: one event per run, not per state)."""
        ring = self._ring
        end = ring.written if up_to is None else min(up_to, ring.written)
        if end - self.position > SLOTS:
            self.lost += end - SLOTS - self.position
            self.position = end - SLOTS
        if end <= self.position:
            return []
        numbers = np.arange(self.position, end)
        copied = ring.slots[numbers % SLOTS]  # a copy, while the writer may go on
        complete = numbers > ring.written - SLOTS  # not (being) overwritten while it was copied
        if max_stamp is not None and (held := np.flatnonzero(copied["stamp"] > max_stamp)).size:
            copied, complete, end = copied[:held[0]], complete[:held[0]], self.position + int(held[0])
        self.lost += int(np.count_nonzero(~complete))
        self.position = end
        return self._columns(copied[complete])

    def _columns(self, slots: np.ndarray) -> list[JointStateColumns]:
        """`slots` cut into runs of one names entry and one set of fields."""
        if not len(slots):
            return []
        layouts = np.stack([slots["names"], np.isnan(slots["commanded"][:, 0]),
                            np.isnan(slots["gripper_width"])], axis=1)
        starts = [0, *(np.flatnonzero(np.any(layouts[1:] != layouts[:-1], axis=1)) + 1).tolist()]
        runs: list[JointStateColumns] = []
        for start, stop in zip(starts, [*starts[1:], len(slots)], strict=True):
            run = slots[start:stop]
            names = self._names(int(run[0]["names"]))
            if names is None:  # its names entry was reused already: far too late to draw
                self.lost += len(run)
                continue
            runs.append(JointStateColumns(
                times=run["time"].copy(), measured=run["measured"].copy(),
                commanded=None if np.isnan(run[0]["commanded"][0]) else run["commanded"].copy(),
                gripper_widths=None if np.isnan(run[0]["gripper_width"]) else run["gripper_width"].copy(),
                object_names=names, object_poses=run["poses"][:, :len(names)].copy(),
            ))
        return runs

    def _names(self, number: int) -> tuple[str, ...] | None:
        entry = self._ring.names[number % NAME_TABLE]
        if int(entry["number"]) != number:
            return None
        text = bytes(entry["text"][:int(entry["length"])]).decode()
        return tuple(text.split("\0")) if text else ()

