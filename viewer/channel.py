"""A one-way channel that moves numpy-laden objects to another process at little cost to the sender.

Objects are pickled with protocol 5: the big array buffers stay out of the pickle and are copied
into a ring of shared memory, and only the small pickle header and the buffers' places in the ring
go through the pipe. So shipping a 2 x 16 x 224 x 224 Q-map costs the sender a ~2 ms memcpy, not a
pickle copy plus a hundred 64 KB pipe writes. A contiguous buffer is copied by a memoryview, which
keeps the GIL: numpy's copy lets it go, and taking it back while the run's loop steps MuJoCo (which
lets it go and takes it back at every physics step) cost the sending thread ~100 futex calls a copy
and the loop a wake-up at every step meanwhile (bench_viewer_steps, recording: the step time
+2.8 % with numpy's copies, +1.1 % with these). An array that is not contiguous (numpy would pickle
its data in-band: the learned policy's Q-maps are views) goes with the memory it spans, copied the
same way (a view with negative strides, or spanning over 4x its data, is gathered by numpy).
The receiver copies the buffers out at once and writes up to where the ring is free again into the
ring's own header, in the shared memory, where the sender looks when it needs room: no message
back, so no thread of the sender's process wakes (and takes the GIL from its loop) for every
message read.
"""

from __future__ import annotations

import io
import mmap
import os
import pickle
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

RING_BYTES = 64 * 1024 * 1024  # a few decisions' Q-maps and observations in flight
INLINE_BYTES = 8 * 1024  # smaller buffers travel inside the pickle (a 64 KB pipe holds few bigger)
ALIGN = 64
HEADER_BYTES = 4096  # before the spans: the reader's freed position (a page, so spans stay aligned)
ROOM_POLL_S = 0.002  # how often a writer waiting for room looks at the reader's freed position


class ReceiverGone(Exception):
    """The other end stopped listening (its process ended, or the channel is closing)."""


def _aligned(size: int) -> int:
    return (size + ALIGN - 1) // ALIGN * ALIGN


class SharedRing:
    """Bytes in shared memory handed out as contiguous spans, freed in the order they were taken.

    The memory is an anonymous memfd: the child gets its descriptor (pass_fds), so there is no
    name to clean up and nothing is left behind when either side is killed. Both sides map it
    populated, so the first lap costs no page faults on the forwarder's or the child's time (they
    were ~1 ms a megabyte). Positions only grow;
    a span that would cross the end of the memory starts at the next lap. The writer waits for
    room; the reader's `release(end)` (it is done up to `end`) makes it, by storing `end` in the
    header (one aligned 8-byte store, which x86 makes after the reader's copies out of the spans).
    """

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self.size = os.fstat(fd).st_size - HEADER_BYTES
        self._map = mmap.mmap(fd, HEADER_BYTES + self.size, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE)
        self._buffer = memoryview(self._map)
        self._freed = np.frombuffer(self._map, np.int64, 1, 0)  # written by the reader only
        self._head = 0
        self._writing = threading.Lock()
        self._abandoned = False

    @classmethod
    def create(cls, size: int = RING_BYTES) -> SharedRing:
        fd = os.memfd_create("twin-viewer-ring")
        os.ftruncate(fd, HEADER_BYTES + size)
        return cls(fd)

    @property
    def fileno(self) -> int:
        """The descriptor to hand to the reader's process."""
        return self._fd

    def reserve(self, size: int, since: int | None = None) -> int:
        """The start of `size` free bytes, waiting for the reader to free them if need be.
        Raises ReceiverGone once `abandon()` was called, ValueError for more than the ring holds
        from position `since` on (the start of the message's first span: the reader frees none of
        its spans before all are taken)."""
        if size > self.size:
            raise ValueError(f"{size} bytes do not fit a {self.size}-byte ring")
        with self._writing:
            start = self._head
            if start % self.size + size > self.size:
                start += self.size - start % self.size
            end = start + size
            if since is not None and end - since > self.size:
                raise ValueError(f"{end - since} bytes do not fit a {self.size}-byte ring")
            while end - self.freed > self.size and not self._abandoned:
                time.sleep(ROOM_POLL_S)  # only when the reader is a whole ring behind
            if self._abandoned:
                raise ReceiverGone("the ring's reader is gone")
            self._head = end
            return start

    @property
    def freed(self) -> int:
        """The position before which the reader is done (it may only grow)."""
        return int(self._freed[0])

    def release(self, end: int) -> None:
        """On the reader's side: done with everything before position `end`."""
        if end > self._freed[0]:
            self._freed[0] = end

    def abandon(self) -> None:
        """Fail every writer waiting for room, within ROOM_POLL_S (the reader will never free it)."""
        self._abandoned = True

    def view(self, position: int, size: int) -> memoryview:
        offset = HEADER_BYTES + position % self.size
        return self._buffer[offset : offset + size]

    def close(self) -> None:
        """Unmap and close (a view still held elsewhere keeps the mapping until it is dropped)."""
        del self._freed  # the header's array holds the map open too
        try:
            self._buffer.release()
            self._map.close()
        except BufferError:
            pass
        os.close(self._fd)


def _array_from_buffer(buffer: Any, dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray:
    """Rebuilds, in the receiver, an array that _RingPickler gathered into the ring."""
    return np.frombuffer(buffer, dtype=dtype).reshape(shape)


def _view_from_buffer(buffer: Any, dtype: np.dtype, shape: tuple[int, ...],
                      strides: tuple[int, ...]) -> np.ndarray:
    """Rebuilds, in the receiver, a view that _RingPickler sent with the memory it spans."""
    return np.lib.stride_tricks.as_strided(np.frombuffer(buffer, dtype=dtype), shape, strides)


def _spanned_memory(array: np.ndarray) -> np.ndarray | None:
    """The memory a view with positive strides spans, from its first element to its last, as one
    contiguous array of its dtype (None for any other view, or one that spans over 4x its data)."""
    if min(array.strides) <= 0 or any(stride % array.itemsize for stride in array.strides):
        return None
    extent = sum((n - 1) * stride for n, stride in zip(array.shape, array.strides, strict=True))
    count = extent // array.itemsize + 1
    if count > 4 * array.size:
        return None
    return np.lib.stride_tricks.as_strided(array, (count,), (array.itemsize,))


class _RingPickler(pickle.Pickler):
    """Pickles with the big buffers copied straight into `ring` as they come, each in its span
    (`spans`, in order). numpy pickles a big array that is not contiguous in-band (the learned
    policy's Q-maps, views into padded maps, 6.4 MB per decision, went through the pipe: ~8 ms of
    the sender's CPU), and a contiguous copy first costs ~1600 fresh pages per decision. So such a
    view goes with the memory it spans (the Q-maps: twice their data), copied by a memoryview, and
    is rebuilt with its strides; any other is gathered into its span by numpy."""

    def __init__(self, file: io.BytesIO, ring: SharedRing) -> None:
        super().__init__(file, protocol=5, buffer_callback=self._out_of_band)
        self._ring = ring
        self.spans: list[tuple[int, int]] = []
        self._gathered: int | None = None  # address of the span reducer_override just filled

    def reducer_override(self, obj: Any) -> Any:
        if (isinstance(obj, np.ndarray) and obj.nbytes >= INLINE_BYTES and not obj.dtype.hasobject
                and not (obj.flags.c_contiguous or obj.flags.f_contiguous)):
            spanned = _spanned_memory(obj)
            if spanned is not None:
                span = self._take(spanned.nbytes)
                span.data[:] = spanned.view(np.uint8).data  # keeps the GIL (see the module's docstring)
                self._gathered = span.ctypes.data
                return _view_from_buffer, (pickle.PickleBuffer(span), obj.dtype, obj.shape, obj.strides)
            span = self._take(obj.nbytes)
            np.copyto(span.view(obj.dtype).reshape(obj.shape), obj)
            self._gathered = span.ctypes.data
            return _array_from_buffer, (pickle.PickleBuffer(span), obj.dtype, obj.shape)
        return NotImplemented

    def _out_of_band(self, buffer: pickle.PickleBuffer) -> bool:
        raw = buffer.raw()
        if raw.nbytes < INLINE_BYTES:
            return True  # in the pickle
        source = np.frombuffer(raw, dtype=np.uint8)
        if source.ctypes.data != self._gathered:  # not already in the ring
            self._take(raw.nbytes).data[:] = raw  # keeps the GIL (see the module's docstring)
        self._gathered = None
        return False

    def _take(self, size: int) -> np.ndarray:
        since = self.spans[0][0] if self.spans else None
        position = self._ring.reserve(_aligned(size), since=since)
        self.spans.append((position, size))
        return np.frombuffer(self._ring.view(position, size), dtype=np.uint8)


class ChannelSender:
    """Sends objects through `connection`, their big buffers through `ring`; thread-safe."""

    def __init__(self, connection: Connection, ring: SharedRing) -> None:
        self._connection = connection
        self._ring = ring
        self._lock = threading.Lock()

    def send(self, message: Any, wait_s: float = -1) -> None:
        """Raises ReceiverGone when the receiver has gone away, or when another send still holds
        the channel after `wait_s` seconds (default: wait as long as it takes); the message is lost.
        ValueError for a message whose buffers do not fit the ring together."""
        if not self._lock.acquire(timeout=wait_s):
            raise ReceiverGone(f"the channel is still busy after {wait_s:g} s")
        try:  # spans are taken and announced in the same order
            header = io.BytesIO()
            pickler = _RingPickler(header, self._ring)
            pickler.dump(message)
            try:
                self._connection.send((header.getvalue(), pickler.spans))
            except (OSError, ValueError) as error:  # broken pipe, or closed here
                raise ReceiverGone(str(error)) from None
        finally:
            self._lock.release()


class ChannelReceiver:
    """Receives what a ChannelSender sent, freeing the ring's spans as it copies them out."""

    def __init__(self, connection: Connection, ring: SharedRing) -> None:
        self._connection = connection
        self._ring = ring

    def poll(self, timeout: float) -> bool:
        return self._connection.poll(timeout)

    def receive(self) -> Any:
        """The next object (waits for it); EOFError once the sender is gone."""
        header, spans = self._connection.recv()
        buffers = [bytearray(self._ring.view(position, size)) for position, size in spans]
        if spans:
            position, size = spans[-1]
            self._ring.release(position + _aligned(size))
        return pickle.loads(header, buffers=buffers)
