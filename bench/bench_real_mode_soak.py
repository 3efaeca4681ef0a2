"""Real-mode soak: `twin run --mode real` against `twin emulate` on loopback, one fresh emulated scene
per episode (the emulator's table is not refilled, so a second episode on it would find it empty),
with an optional CPU stress loop beside it. Records per episode the wall time, the actions, the
completion and how the run ended (any stop reason), and the load average while it ran.

    .venv/bin/python bench/bench_real_mode_soak.py [--episodes 10] [--scenario static-medium]
        [--seed 5] [--stress 1] [--fast] [--out FILE]

Episode i is emulator scene `--seed + i`. The calibration is the cell's configured camera pose (the
emulator's camera sits ~5 mm / 0.7 deg off it, as a real cell's would before calibration). By
default the shipped cell (override capped at 20 %); `--fast` lifts the cap to 100 % as the tests do.
Not a test: prints one line per episode and saves bench/results/real_mode_soak.json (or --out) with
the machine, versions, seeds and commit. Exit 1 if any episode stopped or failed.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from datetime import date
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from benchlib import RESULTS_DIR, provenance, source_commit  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402

RESULTS = RESULTS_DIR / "real_mode_soak.json"
STRESS = "while True: pass"


def _calibration_from_config(path: Path) -> Path:
    """A calibration file holding the cell's configured camera pose and intrinsics."""
    from calibration.board import BoardSpec
    from calibration.calib_file import SUMMARY_KEYS, Calibration, save_calibration
    from twin.config import load_cell_config

    config = load_cell_config()
    calibration = Calibration(camera_pose=config.camera.pose, intrinsics=config.camera.intrinsics,
                              depth_scale=1.0, method="configured",
                              residuals=dict.fromkeys(SUMMARY_KEYS, 0.1),
                              board=BoardSpec(), camera_serial="emulator", date=str(date.today()))
    return save_calibration(calibration, path)


def _fast_cell(path: Path) -> Path:
    from twin.config import DEFAULT_CELL_FILE

    path.write_text(DEFAULT_CELL_FILE.read_text().replace("max_override_pct = 20", "max_override_pct = 100"))
    return path


class LoadSampler:
    """The 1-minute load average, sampled every `period_s` while the episode runs."""

    def __init__(self, period_s: float = 5.0) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, args=(period_s,), daemon=True)

    def _sample(self, period_s: float) -> None:
        while True:
            self.samples.append(round(os.getloadavg()[0], 2))
            if self._stop.wait(period_s):
                return

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def episode(seed: int, args: argparse.Namespace, work: Path, cell: Path | None,
            calibration: Path) -> dict:
    twin = [sys.executable, "-m", "twin.cli"]
    cell_flags = ["--cell", str(cell)] if cell else []
    emulate = [*twin, "emulate", "--json", *cell_flags, "--port", "0", "--event-port", "0",
               "--file-port", "0", "--camera-port", "0", "--scenario", args.scenario, "--seed", str(seed),
               "--log", str(work / f"emulator-{seed}.jsonl")]
    server = subprocess.Popen(emulate, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        info = json.loads(server.stdout.readline() or "{}")
        if "ports" not in info:
            raise SystemExit(f"twin emulate did not start: {server.stderr.read()[-2000:]}")
        run = [*twin, "run", "--mode", "real", "--robot", "127.0.0.1", "--robot-ports",
               ",".join(map(str, info["ports"])), "--camera", f"emulator:{info['camera_port']}",
               "--calibration", str(calibration), *cell_flags, "--episodes", "1", "--seed", str(seed),
               "--yes", "--json", *(["--max-speed", "100"] if args.fast else [])]
        started = time.perf_counter()
        with LoadSampler() as load:
            result = subprocess.run(run, capture_output=True, text=True, timeout=args.timeout)
        wall = time.perf_counter() - started
    finally:
        server.send_signal(signal.SIGINT)
        try:
            _, emulator_err = server.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            _, emulator_err = server.communicate()
    lines = result.stdout.strip().splitlines()
    summary = json.loads(lines[-1]) if result.returncode == 0 and lines else {}
    errors = [line for line in result.stderr.strip().splitlines() if line.startswith("twin run: error:")]
    ends = [line for line in lines if "episode ends:" in line]
    return {
        "seed": seed,
        "returncode": result.returncode,
        "wall_s": round(wall, 1),
        "actions": summary.get("actions", sum(1 for line in lines if " action " in line)),
        "completion": summary.get("completion"),
        "episode_end": ends[-1].split("episode ends:", 1)[1].strip() if ends else None,
        "stop_reason": errors[-1] if errors else None,
        "mirror_rate_hz": summary.get("mirror_rate_hz"),
        "mirror_lag_p99_ms": summary.get("mirror_lag_p99_ms"),
        "emulator_lag_warnings": sum("behind real time" in line for line in emulator_err.splitlines()),
        "load_1min": {"min": min(load.samples), "max": max(load.samples),
                      "mean": round(sum(load.samples) / len(load.samples), 2)},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--scenario", default="static-medium")
    parser.add_argument("--seed", type=int, default=5, help="episode i is emulator scene seed + i")
    parser.add_argument("--stress", type=int, default=1, help="busy loops beside the soak (0: none)")
    parser.add_argument("--fast", action="store_true", help="override cap 100 %% (as the tests)")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per episode")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    stress = [subprocess.Popen([sys.executable, "-c", STRESS]) for _ in range(args.stress)]
    episodes = []
    started = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="twin-soak-") as tmp:
            work = Path(tmp)
            cell = _fast_cell(work / "cell.toml") if args.fast else None
            calibration = _calibration_from_config(work / "calibration.json")
            for i in range(args.episodes):
                record = episode(args.seed + i, args, work, cell, calibration)
                episodes.append(record)
                print(json.dumps(record), flush=True)
    finally:
        for process in stress:
            process.kill()
            process.wait()
    bad = [e for e in episodes if e["returncode"] != 0]
    result = {
        "command": " ".join(["bench/bench_real_mode_soak.py", *(argv if argv is not None else sys.argv[1:])]),
        "scenario": args.scenario, "seeds": [e["seed"] for e in episodes], "stress_loops": args.stress,
        "override_cap_pct": 100 if args.fast else 20,
        "episodes": episodes, "stopped_or_failed": len(bad),
        "total_wall_s": round(time.perf_counter() - started, 1),
        "total_actions": sum(e["actions"] for e in episodes),
        "commit": source_commit(), "machine": provenance(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json_atomic(args.out, result)
    print(f"{len(episodes)} episodes, {len(bad)} stopped or failed, {result['total_actions']} actions, "
          f"{result['total_wall_s']:.0f} s; saved {args.out}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
