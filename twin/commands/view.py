"""`twin view RUN.rrd`: serve Rerun's web viewer for a recording, from the installed wheel, on
127.0.0.1 (another address only with --host). Runs until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from twin.argtypes import PORT
from twin.errors import TwinError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("view", help="serve the Rerun web viewer for a recording (.rrd)")
    parser.add_argument("recording", metavar="RUN.rrd", help="a recording made with `twin run --record`")
    parser.add_argument("--port", type=PORT, default=9090, help="web viewer port (default 9090)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.set_defaults(func=view)


def check_recording(path: Path) -> None:
    """Raise a one-line TwinError unless `path` is a readable Rerun recording."""
    if not path.is_file():
        raise TwinError(f"recording {path} does not exist")
    from rerun.chunk import RrdReader

    try:
        if not RrdReader(path).recordings():
            raise TwinError(f"recording {path} holds no Rerun recording")
    except (OSError, ValueError, RuntimeError) as error:
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise TwinError(f"recording {path} is not a Rerun .rrd file ({first_line})") from None


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def view(args: argparse.Namespace) -> int:
    from viewer.rerun_server import RerunWebServer

    path = Path(args.recording)
    check_recording(path)
    server = RerunWebServer(args.host, args.port, recordings=[path.resolve()])
    signal.signal(signal.SIGTERM, _interrupt)  # a plain `kill` also stops the child server
    print(f"twin view: serving {path} at {server.url}  (Ctrl-C to stop)", flush=True)
    try:
        code = server.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        server.close()
    raise TwinError(f"the rerun web viewer stopped by itself (exit code {code})")
