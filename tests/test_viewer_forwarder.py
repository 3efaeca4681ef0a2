"""The forwarder's timing (viewer.process_host): an observation waits for the decision taken on it,
so that the sinks' process works on both while the arm moves (not while the policy's torch threads
want both cores), but never longer than DECISION_WAIT_S, and not at all while the run is paused.
A decision's Q-maps travel as bytes. A recording host stands in for the sinks' process."""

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
        self.items: list = []

    def send(self, message: tuple, wait_s: float = -1) -> None:
        if message[0] == "events":
            self.items.extend(message[1])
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


def test_a_decisions_q_maps_travel_as_bytes_and_the_published_event_keeps_its_scores(forwarding):
    bus, _, host = forwarding
    mine = bus.subscribe(4)  # another subscriber of the same bus, in the run's process
    grasp = np.random.default_rng(3).normal(size=(16, 224, 224)).astype(np.float32)
    push = np.full((16, 224, 224), -np.inf, np.float32)
    push[2, 100, 120] = 0.25  # a heuristic's one scored pixel
    decision = DecisionEvent(1, 0, PRIMITIVE, 0.5, q_maps={"grasp": grasp, "push": push})
    bus.publish(decision)
    host.wait_for("DecisionEvent")
    (sent,) = host.items
    assert sent.step == 1 and sent.primitive == PRIMITIVE and sent.q_value == 0.5
    levels = {kind: quantised.levels for kind, quantised in sent.q_maps.items()}
    assert all(level.dtype == np.uint8 and level.shape == (16, 224, 224) for level in levels.values())
    assert sum(level.nbytes for level in levels.values()) == (grasp.nbytes + push.nbytes) // 4
    assert np.count_nonzero(levels["push"]) == 1 and sent.q_maps["push"].high == 0.25
    within = float(grasp.max() - grasp.min()) / 500  # half a level
    assert sent.q_maps["grasp"].scores(7) == pytest.approx(grasp[7], abs=within)
    assert mine.get(timeout=1) is decision and decision.q_maps["grasp"] is grasp  # untouched
