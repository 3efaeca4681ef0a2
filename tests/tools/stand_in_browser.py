"""A stand-in for a browser on the Viser viewer: a websocket client that viser counts as connected
(it reports a camera, as the page does once it has drawn) and that reads everything the server
sends. For tests and benchmarks that need "someone is watching" without a headless Chromium
competing for the cores: `python tests/tools/stand_in_browser.py PORT` runs one until the server stops.
"""

from __future__ import annotations

import contextlib
import sys
import threading

import msgspec
import viser
from viser import _messages
from websockets.sync.client import connect


class StandInBrowser:
    """Connects to the viser server on 127.0.0.1:`port` and drains it on its own thread."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.messages = 0
        self.bytes = 0
        self._socket = connect(f"ws://{host}:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                               max_size=None)
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -0.5, 0.5), fov=1.0, near=0.01, far=100.0,
            image_height=480, image_width=640, look_at=(0.0, 0.4, -0.37), up_direction=(0.0, 0.0, 1.0))
        self._socket.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
        self._thread = threading.Thread(target=self._read, name="stand-in-browser", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        with contextlib.suppress(Exception):  # the server closed the connection
            for message in self._socket:
                self.messages += 1
                self.bytes += len(message)

    def wait_closed(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def close(self) -> None:
        self._socket.close()
        self._thread.join(timeout=5)


if __name__ == "__main__":
    StandInBrowser(int(sys.argv[1])).wait_closed()
