"""Rerun's web viewer served from the installed wheel on a loopback address, as a child process.

The SDK's own `serve_grpc` / `serve_web_viewer` bind every interface, so the `rerun` binary is run
with `--bind HOST --serve-web` instead: it hosts the web viewer on `web_port` and a gRPC proxy on
`grpc_port`, optionally preloaded with recordings. Used live (`--viewer rerun`, the recorder
streams into the proxy) and for `twin view RUN.rrd`.
"""

from __future__ import annotations

import os
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

import rerun_cli

from twin.errors import TwinError
from viewer.sink import ensure_port_free, free_port

RERUN_BINARY = Path(rerun_cli.__file__).parent / "rerun"
START_TIMEOUT = 15.0


def _listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


class RerunWebServer:
    """A running `rerun --serve-web` bound to `host`; `close()` stops it."""

    def __init__(self, host: str = "127.0.0.1", web_port: int = 9090, grpc_port: int | None = None,
                 recordings: list[Path] | None = None) -> None:
        ensure_port_free(host, web_port, "rerun web viewer")
        self.host = host
        self.web_port = web_port
        self.grpc_port = grpc_port or free_port(host)
        ensure_port_free(host, self.grpc_port, "rerun gRPC server")
        command = [
            str(RERUN_BINARY), "--bind", host, "--serve-web", "--web-viewer-port", str(web_port),
            "--port", str(self.grpc_port), "--threads", "1", *[str(p) for p in recordings or []],
        ]
        env = dict(os.environ, RUST_LOG="warn")
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 - held open for the child's lifetime (a pipe
        # could fill up and stall the server), closed in close()
        self._process = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=self._log, stderr=self._log, env=env
        )
        deadline = time.monotonic() + START_TIMEOUT
        while not (_listening(host, web_port) and _listening(host, self.grpc_port)):
            if self._process.poll() is not None:
                self._log.seek(0)
                error = self._log.read().decode(errors="replace").strip().splitlines()
                self._log.close()
                raise TwinError(f"rerun web viewer exited at start: {error[-1] if error else 'no message'}")
            if time.monotonic() > deadline:
                self.close()
                raise TwinError(
                    f"rerun web viewer did not listen on {host}:{web_port} within {START_TIMEOUT:.0f} s"
                )
            time.sleep(0.05)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The page to open: the web viewer, told where its data comes from."""
        return f"http://{self.host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    @property
    def running(self) -> bool:
        return self._process.poll() is None

    def wait(self) -> int:
        return self._process.wait()

    def close(self) -> None:
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self._log.close()
