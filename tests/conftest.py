"""Fixtures shared by several test files."""

from __future__ import annotations

import gc
import os
import signal
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C acts in this process and in the commands the tests start, as at a terminal.

    A runner started in the background by a script (`cmd &`, nohup) inherits SIGINT ignored, and so
    does every process it starts: then `twin run` and `twin emulate` ignored the tests' Ctrl-C and
    the tests of Ctrl-C in this process saw no KeyboardInterrupt. A handled signal is reset to its
    default in a started command, so this restores both.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="module", autouse=True)
def frozen_gc() -> Iterator[None]:
    """What earlier test files left alive is not scanned by the garbage collector during this one.

    One full collection stalls every thread of the process: ~85 ms over the ~240k objects of a
    `twin run --mode real` start-up on 2 cores, and the suite's process holds far more by its last
    files. There the in-process controller emulator once answered late enough that the driver's
    joint reading was 0.256 s old against its 0.25 s limit. `twin run --mode real` freezes its
    start-up objects the same way.
    """
    gc.freeze()
    yield
    gc.unfreeze()


@pytest.fixture
def busy_port() -> Iterator[int]:
    """A loopback port something is listening on for the duration of the test."""
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        yield holder.getsockname()[1]


@pytest.fixture(scope="session")
def local_ray() -> Iterator[object]:
    """One small local Ray for every test that needs it (starting one costs ~6 s on 2 cores);
    twin.distributed.connect finds it initialised and keeps it. Its workers import the benchmarks'
    modules as a benchmark's own driver's would (from the script's folder)."""
    ray = pytest.importorskip("ray")
    bench = str(Path(__file__).resolve().parent.parent / "bench")
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([bench, *([before] if before else [])])
    try:  # Ray's processes inherit the environment they are started with
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        if before is None:
            os.environ.pop("PYTHONPATH")
        else:
            os.environ["PYTHONPATH"] = before
    yield ray
    ray.shutdown()
