"""Starting the viewer sinks (their base is viewer.sink): `start_sinks` runs them in a child process
(viewer.process_host) so that they do not compete with the loop for the GIL, and `SinkLauncher` is
what the commands layer hands the runtime to call it (twin.interfaces.SinkStarter); `open_sinks`
builds them in the calling process (the child uses it)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

from twin.errors import TwinError
from twin.events import EventBus
from viewer.sink import Sink, SinkRequest, ensure_port_free
from viewer.viser_guard import check_bind_host

log = logging.getLogger(__name__)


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

                viser_sink = ViserSink(bus, control if request.control else None, world, config, host=host,
                                       port=port, announce=False, ghost=request.mode == "real")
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
    one-line error at once, or with --viewer-optional a warning and no live viewer. A host beyond
    loopback needs --viewer-allow-remote (and is warned about) whatever --viewer-optional says."""
    name = request.live_viewer_name
    if name is None:
        return request, []
    remote = check_bind_host(request.host, request.allow_remote)
    try:
        ensure_port_free(request.host, request.port, name)
    except TwinError as error:
        if not request.optional:
            raise
        return replace(request, viewer="none"), [not_started_line(error)]
    return request, [] if remote is None else [remote]


def start_sinks(request: SinkRequest, bus: EventBus, control: Any, world: Any) -> list[Any]:
    """Start the sinks that `request` asks for (a viser or rerun viewer, a recording) in a child
    process and return its handle in a list (empty when nothing runs); each has close().

    The sinks work in their own process so that their CPU never competes with the loop for the
    GIL (viewer.process_host). `control` is the run's RunControl (the page's buttons call it
    through the child); `world` is the SimWorld whose model the viewer draws (sent to the child
    whenever it changes), or None (the robot from twin.description). Start-up failures are
    one-line TwinErrors raised here, or warnings with request.optional.
    """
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


@dataclass(frozen=True)
class SinkLauncher:
    """The sinks a run asked for, started by the runtime once its world exists
    (twin.interfaces.SinkStarter): the commands layer builds it, so the core never imports us."""

    request: SinkRequest

    @property
    def live(self) -> bool:
        return self.request.viewer != "none"

    @property
    def recording(self) -> bool:
        return self.request.record is not None

    def start(self, bus: EventBus, control: Any, world: Any) -> list[Any]:
        return start_sinks(self.request, bus, control, world)
