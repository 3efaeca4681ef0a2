"""Viewer sinks: consumers of the run's events, each on its own thread, never in the loop's way.

Every sink drains its own bounded, drop-oldest `EventBus` subscription, so a slow browser or disk
loses old frames instead of slowing the arm or the trainer. A sink that fails while handling an
event warns once and keeps going: a viewer must never stop a run.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import socket
import threading
import time
from typing import Any

from twin.errors import TwinError
from twin.events import Event, EventBus, Subscription

log = logging.getLogger(__name__)


class Sink:
    """Base of the viewer sinks: a thread that hands each event to `handle` and calls `tick`
    at least every `tick_interval` seconds (for coalesced updates), until `close`."""

    queue_size = 256
    tick_interval = 1 / 60

    def __init__(self, bus: EventBus, name: str) -> None:
        self._bus = bus
        self._subscription: Subscription = bus.subscribe(self.queue_size)
        self._stop = threading.Event()
        self._idle = threading.Event()
        self._failed_once = False
        self.cpu_seconds = 0.0  # CPU time of the sink's own thread, known once it has stopped
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    @property
    def dropped(self) -> int:
        """Events lost to a full queue (the sink fell behind)."""
        return self._subscription.dropped

    def handle(self, event: Event) -> None:
        raise NotImplementedError

    def tick(self) -> None:
        """Called between events; override to flush coalesced state."""

    def shutdown(self) -> None:
        """Release the sink's resources (servers, files) after its thread stopped."""

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Block until the queue is drained and handled (for tests and orderly shutdown)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._idle.clear()
            if self._idle.wait(timeout=max(0.0, deadline - time.monotonic())) and self._drained():
                return True
        return False

    def _drained(self) -> bool:
        return self._subscription._queue.empty()

    def _run(self) -> None:
        started_cpu = time.thread_time()
        try:
            self._loop()
        finally:
            self.cpu_seconds = time.thread_time() - started_cpu

    def _loop(self) -> None:
        last_tick = time.monotonic()
        while not self._stop.is_set():
            event = self._subscription.get(timeout=self.tick_interval)
            if event is not None:
                self._guarded(self.handle, event)
            now = time.monotonic()
            if event is None or now - last_tick >= self.tick_interval:
                self._guarded(self.tick)
                last_tick = now
            if event is None or self._drained():
                self._idle.set()

    def _guarded(self, function: Any, *args: Any) -> None:
        try:
            function(*args)
        except Exception as error:  # a viewer bug must not stop the run: warn once, keep going
            if not self._failed_once:
                self._failed_once = True
                log.warning("%s: %s: %s (further errors not shown)", self._thread.name,
                            type(error).__name__, error, exc_info=True)

    def close(self) -> None:
        """Stop after the events already queued are handled, then release resources."""
        self.wait_idle(timeout=2.0)
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        with contextlib.suppress(ValueError):  # already unsubscribed
            self._bus.unsubscribe(self._subscription)
        self.shutdown()


def ensure_port_free(host: str, port: int, what: str) -> None:
    """Raise a one-line TwinError when `host:port` cannot be listened on (busy or not ours).

    Viser would silently move to the next port; the user asked for this one, so say so instead.
    """
    if not 0 < port < 65536:
        raise TwinError(f"{what} port {port}: expected 1..65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
            probe.listen(1)
        except OSError as error:
            raise TwinError(
                f"{what} cannot listen on {host}:{port} ({error.strerror or error}); "
                f"choose another with --viewer-port"
            ) from None


def free_port(host: str = "127.0.0.1") -> int:
    """A port the OS says is free now (for helper servers the user does not address directly)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def _warn_not_started(error: TwinError) -> None:
    log.warning("viewer not started: %s", error)
    print(f"warning: viewer not started: {error}", flush=True)


def start_sinks(args: argparse.Namespace, bus: EventBus, control: Any, world: Any) -> list[Sink]:
    """Start the sinks that `args` asks for (--viewer viser|rerun, --record FILE) and return them.

    `control` is the run's RunControl (the viewer's pause / resume / single-step buttons call it);
    `world` is the SimWorld whose model the viewer draws, or None in real mode (the robot is then
    built from twin.description). A viewer that cannot start raises TwinError, or warns and is left
    out when args.viewer_optional is set; a recorder that cannot write always raises.
    """
    from twin.config import load_cell_config

    config = load_cell_config(getattr(args, "cell", None))
    viewer = getattr(args, "viewer", "none") or "none"
    record = getattr(args, "record", None)
    host = getattr(args, "viewer_host", "127.0.0.1")
    port = getattr(args, "viewer_port", 8080)
    sinks: list[Sink] = []
    try:
        if viewer == "viser":
            try:
                from viewer.viser_viewer import ViserSink

                sinks.append(ViserSink(bus, control, world, config, host=host, port=port))
            except TwinError as error:
                if not getattr(args, "viewer_optional", False):
                    raise
                _warn_not_started(error)
        if viewer == "rerun" or record:
            from viewer.rerun_recorder import RerunSink

            live = (host, port) if viewer == "rerun" else None
            try:
                sinks.append(RerunSink(bus, config, world, path=record, live=live))
            except TwinError as error:
                if live is None or not getattr(args, "viewer_optional", False):
                    raise
                _warn_not_started(error)
                if record:  # the recording was asked for too: it must start (or fail loudly)
                    sinks.append(RerunSink(bus, config, world, path=record))
    except BaseException:
        for sink in sinks:
            sink.close()
        raise
    for sink in sinks:
        sink.start()
    return sinks
