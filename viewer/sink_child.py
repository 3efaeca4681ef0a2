"""The viewer sinks' own process: the existing ViserSink / RerunSink, fed from the parent's channel.

Started as `python -m viewer.sink_child EVENTS REPLIES RING JOINTS` (four inherited descriptors:
the channel's pipe, the reply pipe, the channel's ring and the joint states' ring). The parent
(viewer.process_host) sends ("start", SinkRequest, (MjModel, qpos) or None, has_control) first, then
("events", [Event, ...], marks) with runs of joint states packed (viewer.joint_columns),
("model", (MjModel, qpos)) when its SimWorld recompiled, ("paused", bool), ("sync", n, timeout) and
("close",). Most joint states come by the viewer.joint_ring instead: before each item of an
"events" message the states published before it (its mark) are read from the ring, the rest when
the pipe is empty; a state stamped with more models than have arrived waits for its model. Events
go onto a local EventBus, so each sink keeps its own thread and bounded, drop-oldest queue exactly
as it had in the run's process; joint states stay packed there, a JointStateColumns per run.
Replies go back on the second pipe:
("ready", lines, sink count) or ("failed", one line) once at start, ("control", action) for the
page's buttons, ("watched", bool) whenever whether anyone may be watching live changes (the parent
then forwards 10 or 4 times a second), ("synced", n) and ("closed", CPU s). The channel's ring is
freed in its own shared header, not by a reply (viewer.channel).

Once started, the child runs at a lower priority (nice +10), so on busy cores the scheduler
favours the run; it ignores Ctrl-C (the parent closes it in order, so the .rrd is finished) and
exits when the parent's end of the channel closes: no orphan server keeps the port.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from twin.errors import TwinError
from twin.events import EventBus
from viewer.channel import ChannelReceiver, SharedRing
from viewer.joint_ring import JointStateReader, JointStateRing
from viewer.sinks import open_sinks

CHECK_S = 0.25  # how often the child looks whether its parent is still there and a browser came or went
WATCHED_POLL_S = 1 / 40  # how often it reads the joint states' ring while someone watches live
NICENESS = 10  # added once started: on busy cores the run goes first, the viewer lags and drops frames


class Replies:
    """The pipe back to the parent, shared by the main thread and the viewer's button callbacks."""

    def __init__(self, connection: Connection) -> None:
        self._connection = connection
        self._lock = threading.Lock()

    def send(self, *message: Any) -> None:
        with self._lock, contextlib.suppress(OSError):  # the parent is gone: nobody to tell
            self._connection.send(message)


class ControlRelay:
    """Stands in for the parent's RunControl: buttons become messages, `is_paused` is the parent's
    last word on it."""

    def __init__(self, replies: Replies) -> None:
        self._replies = replies
        self.is_paused = False

    def pause(self) -> None:
        self._replies.send("control", "pause")

    def resume(self) -> None:
        self._replies.send("control", "resume")

    def single_step(self) -> None:
        self._replies.send("control", "single_step")

    def request_stop(self) -> None:
        self._replies.send("control", "request_stop")


class _Qpos:
    def __init__(self, qpos: np.ndarray | None) -> None:
        self.qpos = np.zeros(0) if qpos is None else qpos


class ReceivedWorld:
    """The parent's SimWorld as the sinks read it: `model` (replaced when the parent's was) and
    `data.qpos`."""

    def __init__(self, model: Any, qpos: np.ndarray | None) -> None:
        self.replace(model, qpos)

    def replace(self, model: Any, qpos: np.ndarray | None) -> None:
        self.data = _Qpos(qpos)  # before the model: a sink that sees the new model sees its qpos
        self.model = model


def lower_priority(increment: int) -> None:
    """Make every thread of this process `increment` nicer (Linux keeps a nice value per thread;
    threads started later inherit their starter's). Done after start-up, so that a busy machine
    does not hold up the run's start while the viewer imports and binds its port."""
    for tid in (int(task) for task in os.listdir("/proc/self/task")):
        with contextlib.suppress(OSError):  # a thread that just ended
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + increment))


class JointStates:
    """The joint states' ring as the child replays it onto its bus: a JointStateColumns per run of
    states, which the sinks take whole (one by one, handing ~120 states an action through the bus
    and the recorder cost ~10 ms CPU an action)."""

    def __init__(self, ring: JointStateRing, bus: EventBus) -> None:
        self._reader = JointStateReader(ring)
        self._bus = bus
        self.models = 0  # models received after the start one: states stamped with more wait

    def publish(self, up_to: int | None = None) -> None:
        for run in self._reader.read(up_to, max_stamp=self.models):
            self._bus.publish(run)


def main(events_fd: int, replies_fd: int, ring_fd: int, joints_fd: int) -> None:
    """Entry point of the child (`python -m viewer.sink_child EVENTS REPLIES RING JOINTS`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()
    replies = Replies(Connection(replies_fd, readable=False))
    ring = SharedRing(ring_fd)
    channel = ChannelReceiver(Connection(events_fd, writable=False), ring)
    try:
        _, request, model, has_control = channel.receive()
    except (EOFError, OSError):
        return
    world = None if model is None else ReceivedWorld(*model)
    control = ControlRelay(replies) if has_control else None
    bus = EventBus()
    try:
        sinks, lines = open_sinks(request, bus, control, world)
    except TwinError as error:
        replies.send("failed", str(error))
        return
    except Exception as error:  # a bug, but still one line for the user
        replies.send("failed", f"viewer could not start: {type(error).__name__}: {error}")
        return
    replies.send("ready", lines, len(sinks))
    lower_priority(NICENESS)
    joint_ring = JointStateRing(joints_fd)
    try:
        _serve(channel, JointStates(joint_ring, bus), bus, sinks, world, control, replies, parent)
    finally:
        for sink in sinks:
            with contextlib.suppress(Exception):
                sink.close()
        replies.send("closed", time.process_time())
        ring.close()
        joint_ring.close()


def _serve(channel: ChannelReceiver, states: JointStates, bus: EventBus, sinks: list,
           world: ReceivedWorld | None, control: ControlRelay | None, replies: Replies, parent: int) -> None:
    """Hand the parent's messages and joint states to the sinks until it says close, or goes away."""
    watched: bool | None = None  # unknown: the first look tells the parent either way
    next_look = 0.0
    while True:
        if time.monotonic() >= next_look:
            next_look = time.monotonic() + CHECK_S
            now_watched = any(sink.watched for sink in sinks)
            if now_watched != watched:
                watched = now_watched
                replies.send("watched", watched)
        if not channel.poll(WATCHED_POLL_S if watched else CHECK_S):
            states.publish()
            if os.getppid() != parent:
                return
            continue
        try:
            message = channel.receive()
        except (EOFError, OSError):
            return
        kind = message[0]
        if kind == "events":
            _, items, marks = message
            for item, mark in zip(items, marks, strict=True):
                states.publish(up_to=mark)
                bus.publish(item)
        elif kind == "model":
            states.models += 1
            if world is not None and message[1] is not None:
                world.replace(*message[1])
        elif kind == "paused" and control is not None:
            control.is_paused = message[1]
        elif kind == "sync":
            _, asked, timeout = message
            states.publish()
            deadline = time.monotonic() + timeout
            for sink in sinks:
                sink.wait_idle(timeout=max(0.0, deadline - time.monotonic()))
            replies.send("synced", asked)
        elif kind == "close":
            states.publish()
            return
        if not channel.poll(0):
            states.publish()


if __name__ == "__main__":
    main(*(int(fd) for fd in sys.argv[1:5]))
