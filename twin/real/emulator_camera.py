"""`EmulatorCamera`: the emulator's RGB-D stream (twin.real.emulator.camera_stream) as a Camera.

Each `read()` asks for the newest frame. A stream that fails, stalls past the timeout, or keeps
serving a frame whose timestamp does not advance (a frozen camera) raises CameraUnavailableError,
the same error the RealSense raises, so real mode's watchdog treats both alike.
"""

from __future__ import annotations

import socket
import time

from twin.real.emulator import camera_stream
from twin.real.realsense import CameraUnavailableError
from twin.types import CameraIntrinsics, RGBDFrame

DEFAULT_CAMERA_PORT = 1506


class EmulatorCamera:
    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_CAMERA_PORT,
        timeout_s: float = 2.0,
        stale_after_s: float = 0.5,
    ) -> None:
        self.host, self.port = host, port
        self.timeout_s = timeout_s
        self.stale_after_s = stale_after_s
        self._sock: socket.socket | None = None
        self._last_stamp: float | None = None
        self._last_fresh = 0.0
        self.intrinsics: CameraIntrinsics | None = None

    def _connect(self) -> socket.socket:
        if self._sock is None:
            try:
                self._sock = socket.create_connection((self.host, self.port), self.timeout_s)
            except OSError as error:
                raise CameraUnavailableError(
                    f"no emulator camera at {self.host}:{self.port}: {error}"
                ) from None
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self._sock

    def read(self) -> RGBDFrame:
        sock = self._connect()
        try:
            sock.sendall(camera_stream.REQUEST)
            frame = camera_stream.read_frame(sock, time.monotonic() + self.timeout_s)
        except (OSError, ConnectionError, TimeoutError, ValueError) as error:
            self.close()
            raise CameraUnavailableError(f"emulator camera stream failed: {error}") from None
        now = time.monotonic()
        if self._last_stamp is not None and frame.timestamp <= self._last_stamp:
            if now - self._last_fresh > self.stale_after_s:
                raise CameraUnavailableError(
                    f"emulator camera frozen: frame time {frame.timestamp:.3f} s has not advanced "
                    f"for {now - self._last_fresh:.2f} s"
                )
        else:
            self._last_stamp, self._last_fresh = frame.timestamp, now
        self.intrinsics = frame.intrinsics
        return frame

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
