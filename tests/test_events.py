"""The event bus never blocks the publisher: a slow subscriber loses its oldest events instead."""

import threading
import time

import numpy as np

from twin.events import EventBus, JointStateEvent


def _event(i: int) -> JointStateEvent:
    return JointStateEvent(time=float(i), measured=np.zeros(6))


def test_a_full_queue_drops_the_oldest_and_keeps_the_newest():
    bus = EventBus()
    subscription = bus.subscribe(maxsize=3)
    for i in range(10):
        bus.publish(_event(i))
    received = [subscription.get(timeout=0).time for _ in range(3)]
    assert received == [7.0, 8.0, 9.0]
    assert subscription.dropped == 7
    assert subscription.get(timeout=0) is None


def test_publishing_to_a_stalled_subscriber_stays_fast():
    bus = EventBus()
    bus.subscribe(maxsize=4)  # nobody ever reads it
    start = time.perf_counter()
    for i in range(20_000):
        bus.publish(_event(i))
    per_event = (time.perf_counter() - start) / 20_000
    assert per_event < 50e-6


def test_every_subscriber_gets_every_event_it_keeps_up_with():
    bus = EventBus()
    fast, other = bus.subscribe(maxsize=1000), bus.subscribe(maxsize=1000)
    got = []
    reader = threading.Thread(target=lambda: got.extend(fast.get(timeout=1).time for _ in range(100)))
    reader.start()
    for i in range(100):
        bus.publish(_event(i))
    reader.join(timeout=5)
    assert got == [float(i) for i in range(100)]
    bus.unsubscribe(other)
    bus.publish(_event(100))
    assert fast.get(timeout=1).time == 100.0
