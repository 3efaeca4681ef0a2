"""viewer.channel: objects with numpy arrays arrive whole and equal, big buffers go through the shared
ring (non-contiguous views too) so the pipe carries only a small header, the ring is freed as the
receiver reads, and a sender waiting for room fails once the receiver is gone."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from viewer.channel import INLINE_BYTES, ChannelReceiver, ChannelSender, ReceiverGone, SharedRing


class _Pipe:
    """Both ends of a pipe in one process, keeping what went through it."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, list]] = []

    def send(self, item: tuple[bytes, list]) -> None:
        self.sent.append(item)

    def recv(self) -> tuple[bytes, list]:
        return self.sent.pop(0)


@pytest.fixture
def channel():
    ring = SharedRing.create(size=8 * 1024 * 1024)
    pipe = _Pipe()
    yield ChannelSender(pipe, ring), ChannelReceiver(pipe, ring), pipe, ring  # type: ignore[arg-type]
    ring.close()


def test_arrays_of_every_layout_arrive_equal_and_big_ones_skip_the_pipe(channel):
    sender, receiver, pipe, ring = channel
    rng = np.random.default_rng(0)
    q_maps = rng.random((16, 240, 240), dtype=np.float32)[:, 8:-8, 8:-8]  # a cropped view, like the policy's
    message = {"q": q_maps, "fortran": np.asfortranarray(rng.random((300, 200))),
               "small": np.arange(10), "strided": rng.random((1000, 4))[:, 1], "text": "step 3"}
    assert not q_maps.flags.c_contiguous
    sender.send(message)
    header, spans = pipe.sent[0]
    assert len(header) < 4 * INLINE_BYTES  # only the pickle's skeleton and the small arrays
    assert len(spans) == 2  # q and fortran; "small" and "strided" (8000 bytes) travel in the pickle
    received = receiver.receive()
    for key, value in message.items():
        np.testing.assert_array_equal(received[key], value)
    assert received["q"].dtype == np.float32 and received["q"].shape == (16, 224, 224)
    position, size = spans[-1]
    assert ring.freed == position + (size + 63) // 64 * 64  # the reader frees the ring up to its last span


def test_a_sender_waits_for_room_and_goes_on_once_the_reader_frees_it(channel):
    sender, receiver, _, _ = channel
    big = np.ones((3 * 1024 * 1024,), dtype=np.uint8)  # three of these do not fit an 8 MB ring
    sender.send(big)
    sender.send(big)
    done = threading.Event()
    threading.Thread(target=lambda: (sender.send(2 * big), done.set()), daemon=True).start()
    assert not done.wait(0.3)  # the third waits for room
    assert receiver.receive().sum() == big.size
    assert done.wait(5.0)
    assert receiver.receive().sum() == big.size and receiver.receive().sum() == 2 * big.size


def test_a_sender_waiting_for_room_fails_once_the_receiver_is_gone(channel):
    sender, _, _, ring = channel
    big = np.ones((5 * 1024 * 1024,), dtype=np.uint8)
    sender.send(big)
    outcome = []

    def send_again() -> None:
        try:
            sender.send(big)
        except ReceiverGone as error:
            outcome.append(str(error))

    thread = threading.Thread(target=send_again, daemon=True)
    thread.start()
    time.sleep(0.2)
    ring.abandon()
    thread.join(timeout=5.0)
    assert outcome == ["the ring's reader is gone"]


def test_a_message_bigger_than_the_ring_is_refused(channel):
    sender, _, pipe, _ = channel
    with pytest.raises(ValueError, match="do not fit"):
        sender.send(np.ones((9 * 1024 * 1024,), dtype=np.uint8))
    assert pipe.sent == []


def test_a_message_whose_buffers_do_not_fit_the_ring_together_is_refused_not_stuck(channel):
    sender, _, pipe, _ = channel
    half = np.ones((5 * 1024 * 1024,), dtype=np.uint8)  # each fits the 8 MB ring, both do not
    with pytest.raises(ValueError, match="do not fit"):
        sender.send({"a": half, "b": half.copy()})
    assert pipe.sent == []


def test_a_view_goes_with_the_memory_it_spans_and_arrives_with_its_strides(channel):
    sender, receiver, pipe, _ = channel
    padded = np.random.default_rng(1).random((1, 16, 320, 320), dtype=np.float32)
    q_maps = padded[0, :, 48:-48, 48:-48]  # as the learned policy's: a crop of its padded maps
    flipped = np.random.default_rng(2).random((300, 300))[::-1]  # negative strides: gathered instead
    sender.send({"q": q_maps, "flipped": flipped})
    _, spans = pipe.sent[0]
    spanned = (15 * 320 * 320 + 223 * 320 + 224) * 4  # from its first element to its last
    assert [size for _, size in spans] == [spanned, flipped.nbytes]
    received = receiver.receive()
    assert received["q"].strides == q_maps.strides and received["q"].shape == (16, 224, 224)
    np.testing.assert_array_equal(received["q"], q_maps)
    np.testing.assert_array_equal(received["flipped"], flipped)
