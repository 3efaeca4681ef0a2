"""What every benchmark records beside its figures: the machine, the library versions, the time, and
an atomic JSON write (a killed benchmark never leaves half a results file)."""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import os
import platform
import random
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from twin.atomic import write_json_atomic

RESULTS_DIR = Path(__file__).resolve().parent / "results"
LIBRARIES = ("numpy", "mujoco", "torch", "pinocchio", "cv2", "viser", "rerun")


def machine_info() -> dict[str, Any]:
    """The machine, and how busy it was: figures from a loaded machine are not comparable."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
    }


def versions(*names: str) -> dict[str, str]:
    """Python and the version of each named library (default: the project's stack), importing it if
    needed; libraries that are not installed are left out."""
    found = {"python": sys.version.split()[0]}
    for name in names or LIBRARIES:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        found[name] = str(getattr(module, "__version__", "unknown"))
    return found


def source_commit() -> str | None:
    """The commit the benchmark's code came from: the simulation's behaviour is part of what is
    measured, so figures from different commits are not one table."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def provenance() -> dict[str, Any]:
    """machine_info() plus the library versions and torch's thread count, for results files that
    keep their own layout (one entry per run) instead of write_result's."""
    info = {**machine_info(), "versions": versions()}
    if "torch" in sys.modules:
        info["torch_threads"] = sys.modules["torch"].get_num_threads()
    return info


def write_result(path: Path, result: dict[str, Any]) -> Path:
    """Write `result` to `path` as JSON atomically, stamped with machine, versions and time."""
    result = {**result, "machine": machine_info(), "versions": versions(),
              "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    return write_json_atomic(path, result)


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Held while a results file is read, updated and rewritten: benchmarks that fill one table
    may run as several processes (one per core)."""
    with open(path.with_name(f".{path.name}.lock"), "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def stat_cpu_s(stat_path: str) -> float:
    """utime + stime of a process or thread from its /proc stat file."""
    with open(stat_path) as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S


BOOTSTRAP_SAMPLES = 2000


def bootstrap_median_interval(values: list[float], rng: random.Random,
                              level: float = 0.9) -> tuple[float, float]:
    """A bootstrap interval for the median of `values` (resampled with replacement)."""
    medians = sorted(statistics.median(rng.choices(values, k=len(values)))
                     for _ in range(BOOTSTRAP_SAMPLES))
    tail = (1.0 - level) / 2.0
    return medians[int(tail * BOOTSTRAP_SAMPLES)], medians[int((1.0 - tail) * BOOTSTRAP_SAMPLES) - 1]
