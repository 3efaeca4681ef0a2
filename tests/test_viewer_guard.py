"""Who may reach the Viser viewer and who may drive the run from it (viewer.viser_guard): raw
websocket clients with a foreign or the viewer's own Origin, a foreign Host, button clicks with and
without the run's token, a page without --viewer-control, and a host beyond loopback."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import msgspec
import pytest
import viser
from viser import _messages
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from twin.config import load_cell_config
from twin.errors import TwinError
from twin.events import EventBus
from viewer.sink import free_port
from viewer.viser_guard import ViewerGuard, check_bind_host, is_loopback
from viewer.viser_viewer import ViserSink, wait_for_clients


class Controls:
    """Stands in for the run's RunControl: records which buttons acted."""

    is_paused = False

    def __init__(self) -> None:
        self.calls: list[str] = []

    def pause(self) -> None:
        self.calls.append("pause")

    def resume(self) -> None:
        self.calls.append("resume")

    def single_step(self) -> None:
        self.calls.append("single_step")

    def request_stop(self) -> None:
        self.calls.append("request_stop")


class Page:
    """A raw websocket client speaking Viser's protocol, as the page does."""

    def __init__(self, port: int, path: str = "/", origin: str | None = None,
                 name: str = "127.0.0.1") -> None:
        """`name`: the host name in the URL (and so in the Host header); the socket goes to 127.0.0.1."""
        sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.socket = connect(f"ws://{name}:{port}{path}", sock=sock, origin=origin,
                              subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=10)
        self.received = 0  # bytes
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -0.5, 0.5), fov=1.0, near=0.01, far=100.0,
            image_height=480, image_width=640, look_at=(0.0, 0.4, -0.37), up_direction=(0.0, 0.0, 1.0))
        self.send(camera)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def send(self, message: _messages.Message) -> None:
        self.socket.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def click(self, button: viser.GuiButtonHandle) -> None:
        self.send(_messages.GuiUpdateMessage(uuid=button._impl.uuid, updates={"value": True}))

    def _read(self) -> None:
        try:
            for message in self.socket:
                self.received += len(message)
        except Exception:  # the server closed the connection
            pass

    def close(self) -> None:
        self.socket.close()
        self._thread.join(timeout=5)


@pytest.fixture(scope="module")
def controlled():
    """A viewer whose page may drive the run (what --viewer-control starts)."""
    controls = Controls()
    sink = ViserSink(EventBus(), controls, None, load_cell_config(), port=free_port(), announce=False)
    sink.start()
    yield sink, controls
    sink.close()


def _port(sink: ViserSink) -> int:
    return sink.server.get_port()


def _wait(condition, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.parametrize("origin", ["http://evil.example", "http://evil.example:{port}", "null",
                                    "http://127.0.0.1:1", "file://"])
def test_a_handshake_from_a_foreign_origin_is_refused(controlled, origin):
    sink, _ = controlled
    port = _port(sink)
    refused = sink.guard.refused
    with pytest.raises(InvalidStatus) as raised:
        Page(port, origin=origin.format(port=port))
    assert raised.value.response.status_code == 403
    assert sink.guard.refused == refused + 1


def test_a_handshake_from_the_viewers_own_page_is_served(controlled):
    sink, _ = controlled
    port = _port(sink)
    clients = len(sink.server.get_clients())
    pages = [Page(port, origin=f"http://127.0.0.1:{port}"), Page(port, origin=f"http://localhost:{port}")]
    try:
        assert wait_for_clients(sink.server, clients + 2, timeout=10)
        assert _wait(lambda: all(page.received > 10_000 for page in pages)), "the scene was not sent"
    finally:
        for page in pages:
            page.close()


def test_a_foreign_host_header_is_refused_even_for_the_page(controlled):
    """DNS rebinding: a site whose name now points at 127.0.0.1 sends its own name as Host."""
    sink, _ = controlled
    port = _port(sink)
    with pytest.raises(InvalidStatus) as raised:
        Page(port, name="evil.example", origin=f"http://evil.example:{port}")
    assert raised.value.response.status_code == 403

    page = urllib.request.Request(f"http://127.0.0.1:{port}/", headers={"Host": f"evil.example:{port}"})
    with pytest.raises(urllib.error.HTTPError) as http_error:
        urllib.request.urlopen(page, timeout=10)
    assert http_error.value.code == 403
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as own:
        assert own.status == 200 and b"<html" in own.read(2000).lower()


def test_buttons_act_only_for_the_page_with_the_runs_token(controlled):
    sink, controls = controlled
    port = _port(sink)
    viewer = sink.viewer
    assert sink.url.endswith(sink.guard.page_path()) and len(sink.guard.token) >= 20
    clients = len(sink.server.get_clients())
    stranger = Page(port, origin=f"http://127.0.0.1:{port}")
    wrong = Page(port, path="/not-the-token", origin=f"http://127.0.0.1:{port}")
    operator = Page(port, path=sink.guard.page_path(), origin=f"http://127.0.0.1:{port}")
    try:
        assert wait_for_clients(sink.server, clients + 3, timeout=10)
        for page in (stranger, wrong):
            for button in (viewer.pause_button, viewer.step_button, viewer.resume_button, viewer.stop_button):
                page.click(button)
        assert _wait(lambda: viewer.refused_clicks >= 8)
        assert controls.calls == [], "a click without the token drove the run"
        operator.click(viewer.pause_button)
        operator.click(viewer.stop_button)
        assert _wait(lambda: len(controls.calls) == 2)
        assert controls.calls == ["pause", "request_stop"]
    finally:
        for page in (stranger, wrong, operator):
            page.close()


def test_the_tokens_page_is_the_viewers_page():
    """The printed URL (with the token) serves the page, whose websocket then opens on that path."""
    sink = ViserSink(EventBus(), Controls(), None, load_cell_config(), port=free_port(), announce=False)
    try:
        with urllib.request.urlopen(sink.url, timeout=10) as reply:
            assert reply.status == 200 and b"<html" in reply.read(2000).lower()
        other = ViserSink(EventBus(), Controls(), None, load_cell_config(), port=free_port(), announce=False)
        try:
            assert other.guard.token != sink.guard.token  # one per run
        finally:
            other.close()
    finally:
        sink.close()


def test_without_viewer_control_the_page_has_no_buttons():
    sink = ViserSink(EventBus(), None, None, load_cell_config(), port=free_port(), announce=False)
    try:
        assert sink.guard.token is None and sink.url.endswith(f":{_port(sink)}/")
        assert not hasattr(sink.viewer, "pause_button")
        labels = {handle.label for handle in sink.server.gui._gui_input_handle_from_uuid.values()
                  if hasattr(handle, "label")}
        assert not labels & {"Pause", "Resume", "Single step", "Stop"}
    finally:
        sink.close()


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1", "[::1]", "127.0.0.2"])
def test_loopback_hosts_need_no_flag(host):
    assert is_loopback(host)
    assert check_bind_host(host, allow_remote=False) is None


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.5", "robot-cell.example"])
def test_a_host_beyond_loopback_needs_the_flag_and_warns(host):
    expected = f"--viewer-host {host}: binds beyond loopback.*--viewer-allow-remote"
    with pytest.raises(TwinError, match=expected):
        check_bind_host(host, allow_remote=False)
    warning = check_bind_host(host, allow_remote=True)
    assert warning.startswith("warning: ") and host in warning


def test_a_remote_guard_takes_ip_literals_but_not_foreign_names():
    guard = ViewerGuard(bind_host="0.0.0.0")
    assert guard._same_site("192.168.1.5:8080", 8080, 80)
    assert not guard._same_site("192.168.1.5:8081", 8080, 80)
    assert not guard._same_site("evil.example:8080", 8080, 80)
    assert not ViewerGuard()._same_site("192.168.1.5:8080", 8080, 80)  # loopback: loopback names only


def test_twin_run_refuses_a_remote_viewer_host_without_the_flag():
    result = subprocess.run(
        [sys.executable, "-m", "twin.cli", "run", "--viewer", "viser", "--viewer-host", "0.0.0.0",
         "--viewer-port", str(free_port())], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--viewer-host 0.0.0.0: binds beyond loopback" in lines[0], result.stderr


def test_an_ipv6_loopback_viewer_prints_a_url_a_browser_opens():
    import socket as sockets

    if not sockets.has_ipv6:
        pytest.skip("no IPv6 here")
    try:
        sink = ViserSink(EventBus(), Controls(), None, load_cell_config(), host="::1", port=free_port(),
                         announce=False)
    except TwinError as error:
        pytest.skip(f"cannot listen on ::1 here: {error}")
    try:
        assert sink.url.startswith("http://[::1]:") and sink.url.endswith(sink.guard.page_path())
        with urllib.request.urlopen(sink.url, timeout=10) as reply:
            assert reply.status == 200
    finally:
        sink.close()
