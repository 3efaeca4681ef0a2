"""The forwarder's timing (viewer.process_host): an observation waits for the decision taken on it,
so that the sinks' process works on both while the arm moves (not while the policy's torch threads
want both cores), but never longer than DECISION_WAIT_S, and not at all while the run is paused.
A recording host stands in for the sinks' process."""

from __future__ import annotations

import time

import numpy as np
import pytest

from twin.events import DecisionEvent, EventBus, ObservationEvent, OutcomeEvent
from twin.runtime import RunControl
from twin.types import Outcome, Primitive
from viewer import process_host
from viewer.joint_ring import JointStateRing

PRIMITIVE = Primitive("grasp", (0.0, 0.4, -0.36), 0.0)


class _RecordingHost:
    """What the forwarder sends, as (when, the events' type names) per "events" message."""

    def __init__(self) -> None:
        self.sent: list[tuple[float, list[str]]] = []

    def send(self, message: tuple, wait_s: float = -1) -> None:
        if message[0] == "events":
            self.sent.append((time.monotonic(), [type(item).__name__ for item in message[1]]))

    def kinds(self) -> list[str]:
        return [kind for _, kinds in self.sent for kind in kinds]

    def wait_for(self, kind: str, timeout: float = 10.0) -> float:
        """When the first message holding a `kind` event was sent."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for when, kinds in list(self.sent):
                if kind in kinds:
                    return when
            time.sleep(0.01)
        raise AssertionError(f"no {kind} sent in {timeout} s; sent {self.sent}")


@pytest.fixture
def forwarding():
    bus, control, host, ring = EventBus(), RunControl(), _RecordingHost(), JointStateRing.create()
    forwarder = process_host._Forwarder(host, bus, None, control, ring)  # type: ignore[arg-type]
    forwarder.start()
    yield bus, control, host
    forwarder.close()
    ring.close()


def _observation(step: int) -> ObservationEvent:
    return ObservationEvent(step, 0, frame=None, heightmaps=None, camera_pose=np.eye(4))  # type: ignore[arg-type]


def test_an_observation_goes_with_the_decision_taken_on_it(forwarding, monkeypatch):
    monkeypatch.setattr(process_host, "DECISION_WAIT_S", 5.0)
    bus, _, host = forwarding
    bus.publish(OutcomeEvent(0, 0, Outcome(PRIMITIVE, True, 1.0)))
    bus.publish(_observation(1))
    time.sleep(0.4)  # a slow decision: more than one forwarding interval (0.25 s without a browser)
    decided = time.monotonic()
    bus.publish(DecisionEvent(1, 0, PRIMITIVE, 0.5))
    host.wait_for("DecisionEvent")
    assert host.wait_for("ObservationEvent") >= decided
    assert host.kinds() == ["OutcomeEvent", "ObservationEvent", "DecisionEvent"]


def test_an_observation_without_a_decision_goes_after_the_wait(forwarding, monkeypatch):
    monkeypatch.setattr(process_host, "DECISION_WAIT_S", 0.3)
    bus, _, host = forwarding
    published = time.monotonic()
    bus.publish(_observation(0))
    assert host.wait_for("ObservationEvent") - published >= 0.3


def test_a_paused_runs_observation_goes_at_once(forwarding, monkeypatch):
    monkeypatch.setattr(process_host, "DECISION_WAIT_S", 5.0)
    bus, control, host = forwarding
    control.pause()
    published = time.monotonic()
    bus.publish(_observation(0))
    assert host.wait_for("ObservationEvent") - published < 2.5  # the page shows what the paused run sees


def test_pausing_during_the_wait_releases_the_observation(forwarding, monkeypatch):
    monkeypatch.setattr(process_host, "DECISION_WAIT_S", 5.0)
    bus, control, host = forwarding
    bus.publish(_observation(0))
    time.sleep(0.3)
    paused = time.monotonic()
    control.pause()
    assert host.wait_for("ObservationEvent") - paused < 2.5
