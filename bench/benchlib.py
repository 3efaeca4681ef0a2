"""What every benchmark records beside its figures: the machine, the library versions, the time, and
an atomic JSON write (a killed benchmark never leaves half a results file)."""

from __future__ import annotations

import importlib
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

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
    """Versions of the named libraries that are already imported (default: the project's stack)."""
    found = {"python": sys.version.split()[0]}
    for name in names or LIBRARIES:
        module = sys.modules.get(name) or (importlib.import_module(name) if name in ("numpy",) else None)
        if module is not None:
            found[name] = getattr(module, "__version__", "unknown")
    return found


def write_result(name: str, result: dict[str, Any]) -> Path:
    """Write bench/results/<name>.json atomically, stamped with machine, versions and time."""
    result = {**result, "machine": machine_info(), "versions": versions(),
              "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    with tempfile.NamedTemporaryFile("w", dir=RESULTS_DIR, suffix=".tmp", delete=False) as handle:
        json.dump(result, handle, indent=2)
        handle.write("\n")
    os.replace(handle.name, path)
    return path
