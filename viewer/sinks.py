"""Viewer sinks: consumers of the run's events, each on its own thread, never in the loop's way.

Every sink drains its own bounded, drop-oldest `EventBus` subscription, so a slow browser or disk
loses old frames instead of slowing the arm or the trainer. A sink that fails while handling an
event warns once and keeps going: a viewer must never stop a run. `start_sinks` (the runtime's
entry point) runs them in a child process (viewer.process_host) so that they do not compete with
the loop for the GIL either; `open_sinks` builds them in the calling process (the child uses it).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import socket
import threading
import time
from dataclasses import dataclass, replace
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
    """What the user asked to watch (--viewer, --viewer-host/-port, --viewer-optional, --record,
    --cell) and the run's --mode: plain values, so it can be sent to the sinks' process.
    `properties` go into the recording's description (the command, its seed, ...)."""

    viewer: str = "none"
    host: str = "127.0.0.1"
    port: int = 8080
    optional: bool = False
    record: str | None = None
    cell: str | None = None
    mode: str = "sim"
    properties: dict[str, Any] | None = None

    @classmethod
    def from_args(cls, args: argparse.Namespace, properties: dict[str, Any] | None = None) -> SinkRequest:
        record = getattr(args, "record", None)
        cell = getattr(args, "cell", None)
        return cls(viewer=getattr(args, "viewer", "none") or "none",
                   host=getattr(args, "viewer_host", "127.0.0.1"), port=getattr(args, "viewer_port", 8080),
                   optional=bool(getattr(args, "viewer_optional", False)),
                   record=None if record is None else str(record), cell=None if cell is None else str(cell),
                   mode=getattr(args, "mode", "sim"), properties=properties)

    @property
    def wanted(self) -> bool:
        return self.viewer != "none" or self.record is not None

    @property
    def live_viewer_name(self) -> str | None:
        """How the live viewer names itself in errors, or None without one."""
        return LIVE_VIEWER_NAMES.get(self.viewer)


LIVE_VIEWER_NAMES = {"viser": "viser viewer", "rerun": "rerun web viewer"}


def not_started_line(error: TwinError) -> str:
    """The warning printed when an optional viewer could not start."""
    return f"warning: viewer not started: {error}"


def open_sinks(
    request: SinkRequest, bus: EventBus, control: Any, world: Any
) -> tuple[list[Sink], list[str]]:
    """Build and start, in this process, the sinks `request` asks for; returns them and the lines
    to show the user ("viewer: URL", "recording: PATH", warnings).

    `control` is the run's RunControl (or anything with its pause / resume / single_step /
    request_stop / is_paused); `world` is what the viewer draws (see model_scene.drawable_model).
    A viewer that cannot start raises TwinError, or is left out with a warning line when
    request.optional is set; a recorder that cannot write always raises.
    """
    from twin.config import load_cell_config

    config = load_cell_config(request.cell)
    host, port = request.host, request.port
    sinks: list[Sink] = []
    lines: list[str] = []
    try:
        if request.viewer == "viser":
            try:
                from viewer.viser_viewer import ViserSink

                viser_sink = ViserSink(bus, control, world, config, host=host, port=port, announce=False,
                                       ghost=request.mode == "real")
                sinks.append(viser_sink)
                lines.append(f"viewer: {viser_sink.url}")
            except TwinError as error:
                if not request.optional:
                    raise
                lines.append(not_started_line(error))
        if request.viewer == "rerun" or request.record:
            from viewer.rerun_recorder import RerunSink

            live = (host, port) if request.viewer == "rerun" else None
            try:
                recorder = RerunSink(bus, config, world, path=request.record, live=live, announce=False,
                                     properties=request.properties)
            except TwinError as error:
                if live is None or not request.optional:
                    raise
                lines.append(not_started_line(error))
                recorder = None
                if request.record:  # the recording was asked for too: it must start (or fail loudly)
                    recorder = RerunSink(bus, config, world, path=request.record, announce=False,
                                         properties=request.properties)
            if recorder is not None:
                sinks.append(recorder)
                if recorder.recorder.server is not None:
                    lines.append(f"viewer: {recorder.recorder.server.url}")
                if request.record:
                    lines.append(f"recording: {request.record}")
    except BaseException:
        for sink in sinks:
            sink.close()
        raise
    for sink in sinks:
        sink.start()
    return sinks, lines


def show_lines(lines: list[str]) -> None:
    """Print the sinks' lines for the user (once each: not also through the log, which would
    repeat warnings on stderr)."""
    for line in lines:
        print(line, flush=True)


def _probe_live_viewer(request: SinkRequest) -> tuple[SinkRequest, list[str]]:
    """Check the live viewer's port here, before a process is started for it: a busy port is the
    one-line error at once, or with --viewer-optional a warning and no live viewer."""
    name = request.live_viewer_name
    if name is None:
        return request, []
    try:
        ensure_port_free(request.host, request.port, name)
    except TwinError as error:
        if not request.optional:
            raise
        return replace(request, viewer="none"), [not_started_line(error)]
    return request, []


def start_sinks(args: argparse.Namespace, bus: EventBus, control: Any, world: Any,
                properties: dict[str, Any] | None = None) -> list[Any]:
    """Start the sinks that `args` asks for (--viewer viser|rerun, --record FILE) in a child process
    and return its handle in a list (empty when nothing runs); each has close(). `properties`
    describe the run in the recording.

    The sinks work in their own process so that their CPU never competes with the loop for the
    GIL (viewer.process_host). `control` is the run's RunControl (the page's buttons call it
    through the child); `world` is the SimWorld whose model the viewer draws (sent to the child
    whenever it changes), or None (the robot from twin.description). Start-up failures are
    one-line TwinErrors raised here, or warnings with args.viewer_optional, as before.
    """
    request = SinkRequest.from_args(args, properties)
    if not request.wanted:
        return []
    request, lines = _probe_live_viewer(request)
    show_lines(lines)
    if not request.wanted:
        return []
    from viewer.process_host import SinkProcess

    process = SinkProcess(request, bus, control, world)
    show_lines(process.lines)
    if not process.sink_count:
        process.close()
        return []
    return [process]
