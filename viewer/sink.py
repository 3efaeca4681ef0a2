"""The viewer sinks' base and what every sink is started with.

Every sink drains its own bounded, drop-oldest `EventBus` subscription, so a slow browser or disk
loses old frames instead of slowing the arm or the trainer. A sink that fails while handling an
event warns once and keeps going: a viewer must never stop a run. The sinks themselves
(viewer.viser_viewer, viewer.rerun_recorder) build on `Sink`; viewer.sinks starts them.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from dataclasses import dataclass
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
        self._subscription: Subscription = self._subscribe(bus)
        self._stop = threading.Event()
        self._idle = threading.Event()
        self._failed_once = False
        self.cpu_seconds = 0.0  # CPU time of the sink's own thread, known once it has stopped
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _subscribe(self, bus: EventBus) -> Subscription:
        return bus.subscribe(self.queue_size)

    def start(self) -> None:
        self._thread.start()

    @property
    def is_running(self) -> bool:
        return self._thread.is_alive()

    @property
    def watched(self) -> bool:
        """Someone may be looking at this sink live, so its events should reach it promptly
        (a recording alone can take them in batches)."""
        return False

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
            if not self._thread.is_alive():  # stopped (or never started): nothing will drain it
                return self._drained()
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
        next_tick = time.monotonic() + self.tick_interval
        while not self._stop.is_set():
            event = self._subscription.get(timeout=max(0.0, next_tick - time.monotonic()))
            if event is not None:
                self._guarded(self.handle, event)
            now = time.monotonic()
            if now >= next_tick:  # ticks on a fixed grid: exactly 1 / tick_interval a second on average
                self._guarded(self.tick)
                next_tick += self.tick_interval
                if next_tick <= now:  # fell a whole interval behind: start the grid afresh
                    next_tick = now + self.tick_interval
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


@dataclass(frozen=True)
class SinkRequest:
    """What the user asked to watch and the run's mode, as plain values so that it can be sent to
    the sinks' process (the commands layer fills it from --viewer, --viewer-host/-port,
    --viewer-optional, --viewer-control, --viewer-allow-remote, --record, --cell and --mode).
    `properties` go into the recording's description (the command, its seed, ...)."""

    viewer: str = "none"
    host: str = "127.0.0.1"
    port: int = 8080
    optional: bool = False
    control: bool = False  # the page's Pause / Resume / Single step / Stop (with the run's token)
    allow_remote: bool = False  # may listen beyond loopback
    record: str | None = None
    cell: str | None = None
    mode: str = "sim"
    properties: dict[str, Any] | None = None

    @property
    def wanted(self) -> bool:
        return self.viewer != "none" or self.record is not None

    @property
    def live_viewer_name(self) -> str | None:
        """How the live viewer names itself in errors, or None without one."""
        return LIVE_VIEWER_NAMES.get(self.viewer)


LIVE_VIEWER_NAMES = {"viser": "viser viewer", "rerun": "rerun web viewer"}


