"""The parent's side of the viewer sinks' own process: start it, feed it, obey its buttons, stop it.

On 2 cores, sink threads inside the run's process took ~70 ms CPU per action and the loop waited
for the GIL behind them (+25 % wall per action). In a child process they only compete for the
other core. Here a forwarder thread drains a bounded, drop-oldest bus subscription (the loop only
publishes, as before) and ships each event through a viewer.channel (big arrays by shared memory);
the SimWorld's compiled model goes along whenever reset recompiled it, and RunControl's paused flag
whenever it changes. Joint states, the one stream that comes many times a second, skip the
forwarder: the publishing thread writes them into a viewer.joint_ring (each queued event carries
the ring's count, so that the child replays the two streams in the order they were published).
A listener thread applies the page's Pause / Resume / Single step / Stop to the RunControl (the
child frees the channel's ring in shared memory, with no reply to wake it). A child that dies never
stops or slows the run: one warning, and events are dropped from then on. The child
(viewer.sink_child) exits when we do.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from twin.errors import TwinError
from twin.events import (
    DecisionEvent,
    Event,
    EventBus,
    JointStateColumns,
    JointStateEvent,
    ObservationEvent,
    Subscription,
)
from viewer.channel import ChannelSender, ReceiverGone, SharedRing
from viewer.joint_columns import pack_joint_states
from viewer.joint_ring import JointStateRing
from viewer.sink import Sink, SinkRequest

log = logging.getLogger(__name__)

START_TIMEOUT_S = 120.0  # the child imports viser, rerun and mujoco on a busy 2-core machine
DRAIN_TIMEOUT_S = 2.0  # for the forwarder to hand over what is queued at close
CLOSE_TIMEOUT_S = 30.0  # for the child to drain its queues and finish the .rrd
# Forwarder sends per second at most while someone watches live: the arm's joint states take the
# ring, so what is left (observations, decisions, outcomes: a few an action) can wait 0.1 s.
BATCH_HZ = 10.0
UNWATCHED_BATCH_HZ = 4.0  # ... while nobody watches live (only a recording): each send costs the loop
PAUSED_POLL_S = 0.1  # how soon the page shows that the run was paused, when nothing else happens
DECISION_WAIT_S = 0.5  # how long an observation may wait for the decision taken on it (see _gather)
LARGE_EVENTS = (ObservationEvent, DecisionEvent)  # megabytes each: camera frames, Q-maps
CONTROL_ACTIONS = frozenset({"pause", "resume", "single_step", "request_stop"})


def model_message(world: Any) -> tuple[Any, np.ndarray | None] | None:
    """What the child needs to draw `world`: its compiled model and current qpos (None: no world).
    The same pair as model_scene.drawable_model gives, without importing viser into the run."""
    if world is None:
        return None
    model, data = world.model, world.data
    qpos = np.array(data.qpos) if data.qpos.shape[0] == model.nq else None
    return model, qpos


class _JointStateDivert(Subscription):
    """The forwarder's subscription. A joint state (or a batch of them) goes straight into the
    ring, in the publishing thread, once the child has the model of the scene it shows; anything
    else (and a joint state of a scene whose model is not sent yet, which wakes the forwarder to
    send it) queues as (ring count now, event)."""

    def __init__(self, maxsize: int, forwarder: _Forwarder) -> None:
        super().__init__(maxsize)
        self._forwarder = forwarder

    def offer(self, event: Event) -> None:
        forwarder = self._forwarder
        if (isinstance(event, JointStateEvent | JointStateColumns) and forwarder.scene_sent()
                and forwarder.ring.write(event, stamp=forwarder.models_sent)):
            return
        # the queue holds single states: the forwarder packs its own runs of them
        for item in event.unpack() if isinstance(event, JointStateColumns) else [event]:
            super().offer((forwarder.ring.written, item))  # type: ignore[arg-type]


class _Forwarder(Sink):
    """Bus -> channel on its own thread, in batches: whatever queued up since the last send goes in
    one message, BATCH_HZ times a second while someone may watch live, UNWATCHED_BATCH_HZ times
    otherwise; an observation waits for the decision taken on it (see _gather). Each wake-up of
    this thread takes the GIL, and the core, from the loop: with the same events, sending 40 times
    a second made the loop's actions ~7 % slower on 2 cores than sending 4 times a second (hence
    also the joint states' ring). The model and the paused flag go along when they change;
    `models_sent` counts the models sent after the start."""

    queue_size = 256

    def __init__(self, host: SinkProcess, bus: EventBus, world: Any, control: Any,
                 ring: JointStateRing) -> None:
        self._host = host  # all set before subscribing: the bus may offer at once, from any thread
        self._world = world
        self._control = control
        self.ring = ring
        self._sent_model = None if world is None else world.model
        self.models_sent = 0
        self._sent_paused: bool | None = None
        super().__init__(bus, name="viewer-forwarder")
        self.set_watched(False)  # until the child says someone may be watching

    def _subscribe(self, bus: EventBus) -> Subscription:
        return bus.attach(_JointStateDivert(self.queue_size, self))

    def scene_sent(self) -> bool:
        """The child has the model of the world as it is now."""
        return self._world is None or self._world.model is self._sent_model

    @property
    def watched(self) -> bool:
        return self._watched

    def set_watched(self, watched: bool) -> None:
        self._watched = watched
        self.tick_interval = 1.0 / (BATCH_HZ if watched else UNWATCHED_BATCH_HZ)

    def _loop(self) -> None:
        while not self._stop.is_set():
            started = time.monotonic()
            first = self._subscription.get(timeout=PAUSED_POLL_S)
            if first is not None:
                self._guarded(self._forward, self._gather(first))
            self._guarded(self._send_paused)
            if self._drained():
                self._idle.set()
            if first is not None:  # let the next batch gather
                time.sleep(max(0.0, self.tick_interval - (time.monotonic() - started)))

    def _gather(self, first: tuple[int, Event]) -> list[tuple[int, Event]]:
        """`first` and what queued up behind it (at most what the queue holds). A batch that ends
        with an observation waits, up to DECISION_WAIT_S, for the event after it: normally the
        decision taken on it, so that the child's heavy work for both (images, Q-maps: most of its
        CPU) runs while the arm moves on one core, not while the policy's torch threads take both
        (a neighbour busy 20 % of the time at nice 10 slowed a two-thread decision ~9 %). A paused
        run's observation goes at once."""
        batch = [first]
        deadline = time.monotonic() + DECISION_WAIT_S
        while len(batch) < self.queue_size:
            event = self._subscription.get(timeout=0)
            if event is None and self._awaits_decision(batch[-1][1]):
                remaining = deadline - time.monotonic()
                if remaining > 0:
                    event = self._subscription.get(timeout=min(PAUSED_POLL_S, remaining))
                    if event is None:
                        continue  # look again whether the run was paused meanwhile
            if event is None:
                break
            batch.append(event)
        return batch

    def _awaits_decision(self, event: Event) -> bool:
        paused = self._control is not None and self._control.is_paused
        return isinstance(event, ObservationEvent) and not paused and not self._stop.is_set()

    def _forward(self, batch: list[tuple[int, Event]]) -> None:
        if not self.scene_sent():
            message = model_message(self._world)
            self._host.send(("model", message))
            self.models_sent += 1  # before the divert sees the model as sent: its stamps match
            self._sent_model = message[0]
        chunk: list[tuple[int, Event]] = []
        for marked in batch:  # one image-sized event per message, so that every message fits the ring
            chunk.append(marked)
            if isinstance(marked[1], LARGE_EVENTS):
                self._send_events(chunk)
                chunk = []
        if chunk:
            self._send_events(chunk)

    def _send_events(self, chunk: list[tuple[int, Event]]) -> None:
        """("events", items, marks): runs of joint states packed, and for each item the ring's count
        when its (first) event was published."""
        items = pack_joint_states(event for _, event in chunk)
        marks, index = [], 0
        for item in items:
            marks.append(chunk[index][0])
            index += len(item.times) if isinstance(item, JointStateColumns) else 1
        self._host.send(("events", items, marks))

    def _send_paused(self) -> None:
        if self._control is None:
            return
        paused = bool(self._control.is_paused)
        if paused != self._sent_paused:
            self._sent_paused = paused
            self._host.send(("paused", paused))

    def stop_soon(self) -> None:
        """Stop forwarding (from any thread, this one included) and leave the bus."""
        self._stop.set()
        with contextlib.suppress(ValueError):
            self._bus.unsubscribe(self._subscription)


class SinkProcess:
    """The sinks of `request` running in a child process, fed from `bus`.

    Returns once the child reports that its sinks started (raises TwinError with the child's one
    line if they did not). `lines` are what the child has to tell the user ("viewer: URL", ...).
    """

    def __init__(self, request: SinkRequest, bus: EventBus, control: Any, world: Any) -> None:
        self._control = control
        self._closing = False
        self._gone = threading.Event()
        self._warned = False
        self._synced = threading.Condition()
        self._sync_answered = 0
        self._sync_asked = 0
        self.child_cpu_seconds: float | None = None  # the child's own CPU time, known after close
        self._ring = SharedRing.create()
        self._joint_ring = JointStateRing.create()
        events_out, events_in = os.pipe()
        replies_out, replies_in = os.pipe()
        # A fresh interpreter, not a fork (the parent has MuJoCo / EGL / torch state) and not
        # multiprocessing's spawn (which would re-run the caller's main script in the child).
        fds = (events_out, replies_in, self._ring.fileno, self._joint_ring.fileno)
        command = [sys.executable, "-m", "viewer.sink_child", *(str(fd) for fd in fds)]
        try:
            self._process = subprocess.Popen(command, stdin=subprocess.DEVNULL, pass_fds=fds)
        except OSError as error:
            for fd in (events_in, replies_out):
                os.close(fd)
            self._ring.close()
            self._joint_ring.close()
            raise TwinError(f"viewer process could not start: {error}") from None
        finally:
            os.close(events_out)  # the child holds these ends now: its death closes them (EOF here)
            os.close(replies_in)
        self._events = Connection(events_in, readable=False)
        self._replies = Connection(replies_out, writable=False)
        self._channel = ChannelSender(self._events, self._ring)
        try:
            self._channel.send(("start", request, model_message(world), control is not None))
            self.lines, self.sink_count = self._await_start()
        except BaseException:
            self._stop_child(timeout=5.0)
            self._replies.close()
            raise
        # The forwarder before the listener: the listener sets its rate.
        self._forwarder = _Forwarder(self, bus, world, control, self._joint_ring)
        self._listener = threading.Thread(target=self._listen, name="viewer-listener", daemon=True)
        self._listener.start()
        self._forwarder.start()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    @property
    def alive(self) -> bool:
        return not self._gone.is_set() and self._process.poll() is None

    @property
    def watched(self) -> bool:
        """The child's last word on whether anyone may be watching live (a browser on the Viser
        page, or a live Rerun viewer): events then go 10 times a second instead of 4."""
        return self._forwarder.watched

    @property
    def dropped(self) -> int:
        """Events lost to a full queue in the parent (the child fell behind)."""
        return self._forwarder.dropped

    @property
    def forwarder_cpu_seconds(self) -> float:
        """CPU time of the forwarder thread, known once it has stopped."""
        return self._forwarder.cpu_seconds

    # ---- start-up ------------------------------------------------------------------------------
    def _await_start(self) -> tuple[list[str], int]:
        reply = None
        with contextlib.suppress(EOFError, OSError):
            if self._replies.poll(START_TIMEOUT_S):
                reply = self._replies.recv()
        if reply is not None and reply[0] == "ready":
            _, lines, count = reply
            return lines, count
        if reply is not None and reply[0] == "failed":
            raise TwinError(reply[1])
        try:
            code = self._process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            raise TwinError(f"viewer process did not start in {START_TIMEOUT_S:.0f} s") from None
        raise TwinError(f"viewer process ended during start-up (exit code {code})")

    # ---- while running -------------------------------------------------------------------------
    def send(self, message: Any, wait_s: float = -1) -> None:
        """Ship one message to the child; once it is gone, warn once and drop everything."""
        if self._gone.is_set():
            return
        try:
            self._channel.send(message, wait_s)
        except ReceiverGone:
            self._child_gone()
        except ValueError as error:  # bigger than the ring: this one message is lost
            log.warning("viewer: %s not sent: %s", message[0], error)

    def _listen(self) -> None:
        """Apply the child's replies: buttons to the RunControl, whether anyone watches, sync answers."""
        while True:
            try:
                reply = self._replies.recv()
            except (EOFError, OSError):
                break
            kind = reply[0]
            if kind == "watched":
                self._forwarder.set_watched(reply[1])
            elif kind == "control" and reply[1] in CONTROL_ACTIONS and self._control is not None:
                getattr(self._control, reply[1])()
            elif kind == "synced":
                with self._synced:
                    self._sync_answered = max(self._sync_answered, reply[1])
                    self._synced.notify_all()
            elif kind == "closed":
                self.child_cpu_seconds = reply[1]
        self._child_gone()

    def _child_gone(self) -> None:
        first = not self._gone.is_set()
        self._gone.set()
        self._ring.abandon()
        with self._synced:
            self._synced.notify_all()
        forwarder = getattr(self, "_forwarder", None)
        if forwarder is not None:
            forwarder.stop_soon()
        if first and not self._closing and not self._warned:
            self._warned = True
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(timeout=1.0)
            message = (f"viewer process ended unexpectedly (exit code {self._process.returncode}); "
                       f"the run goes on without it")
            print(f"warning: {message}", file=sys.stderr, flush=True)  # once, not also in the log

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until everything published so far was handled by the child's sinks (tests)."""
        deadline = time.monotonic() + timeout
        if not self._forwarder.wait_idle(timeout=timeout):
            return False
        with self._synced:
            self._sync_asked += 1
            asked = self._sync_asked
        self.send(("sync", asked, max(0.1, deadline - time.monotonic())))
        with self._synced:
            return self._synced.wait_for(
                lambda: self._sync_answered >= asked or self._gone.is_set(),
                timeout=max(0.0, deadline - time.monotonic()),
            ) and self._sync_answered >= asked

    # ---- shut-down -----------------------------------------------------------------------------
    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Forward what is queued, let the child drain and close its sinks (the .rrd appears), stop
        it; a child still busy after `timeout` seconds is terminated."""
        if self._closing:
            return
        self._closing = True
        if not self._forwarder.wait_idle(timeout=DRAIN_TIMEOUT_S):  # the child is far behind:
            self._ring.abandon()  # what is still queued here is dropped
        self._forwarder.close()
        self.send(("close",), wait_s=1.0)  # the child also ends at EOF: closing the pipe says it too
        with contextlib.suppress(OSError):
            self._events.close()
        self._stop_child(timeout=timeout)
        self._listener.join(timeout=5.0)
        self._replies.close()

    def _stop_child(self, timeout: float) -> None:
        self._closing = True
        try:
            self._process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            log.warning("viewer process did not stop in %.0f s: terminating it", timeout)
            self._process.terminate()
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(timeout=5.0)
        self._gone.set()
        self._ring.abandon()
        with contextlib.suppress(OSError):
            self._events.close()
        self._ring.close()
        self._joint_ring.close()
