"""HRSS driver on loopback against the emulator: request round-trip latency, the fastest joint-read
rate, the steadiness of the joint poller at 100 and 200 Hz, and spline-point streaming throughput.

    .venv/bin/python bench/bench_hrss.py [--runs 5] [--requests 2000] [--poll-seconds 2] [--out FILE]

Medians over the runs. Not a test: prints and saves bench/results/hrss.json (or --out) with the
machine and versions.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from benchlib import RESULTS_DIR, write_result  # noqa: E402

from twin.real import hrss_protocol as hp  # noqa: E402
from twin.real.hrss_client import HRSSClient  # noqa: E402

RESULTS = RESULTS_DIR / "hrss.json"


def round_trips(client: HRSSClient, count: int) -> np.ndarray:
    """Seconds per GetActualPosition request/reply, one after another."""
    samples = np.empty(count)
    for i in range(count):
        start = time.perf_counter()
        client.joints_deg()
        samples[i] = time.perf_counter() - start
    return samples


def poller_intervals(client: HRSSClient, rate_hz: float, seconds: float) -> np.ndarray:
    stamps: list[float] = []
    client.start_joint_polling(rate_hz, lambda q, t: stamps.append(t))
    time.sleep(seconds)
    client.close()
    return np.diff(np.asarray(stamps))


def spline_stream(client: HRSSClient, points: int) -> float:
    """Points per second accepted by the controller (queued, 10 ms apart, tiny moves)."""
    client.set_operation_mode(hp.OperationMode.AUTO)
    client.set_override(100)
    client.set_servo(True)
    time.sleep(0.15)
    q = client.joints_deg()
    start = time.perf_counter()
    for i in range(points):
        client.spline_point(q + 0.001 * (i % 2), 0.01)
    elapsed = time.perf_counter() - start
    client.abort()
    return points / elapsed


def start_emulator_process(log: Path) -> tuple[subprocess.Popen, tuple[int, int, int]]:
    """`twin emulate` in its own process, as on a real cell (the driver does not share its GIL)."""
    command = [sys.executable, "-m", "twin.cli", "emulate", "--json", "--no-camera", "--log", str(log),
               "--port", "0", "--event-port", "0", "--file-port", "0"]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    info = json.loads(process.stdout.readline())
    return process, tuple(info["ports"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--requests", type=int, default=2000)
    parser.add_argument("--poll-seconds", type=float, default=2.0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        process, ports = start_emulator_process(Path(tmp) / "log.jsonl")
        try:
            for run in range(args.runs):
                client = HRSSClient("127.0.0.1", ports)
                client.connect()
                rtt = round_trips(client, args.requests)
                rate = spline_stream(client, 200)
                client.close()
                fast = HRSSClient("127.0.0.1", ports)
                fast.connect()
                max_rate = 1.0 / np.median(poller_intervals(fast, 10_000.0, args.poll_seconds / 2))
                steady = {}
                for rate_hz in (100, 200):
                    poller = HRSSClient("127.0.0.1", ports)
                    poller.connect()
                    steady[rate_hz] = poller_intervals(poller, float(rate_hz), args.poll_seconds)
                runs.append(
                    {
                        "rtt_median_us": float(np.median(rtt) * 1e6),
                        "rtt_p99_us": float(np.percentile(rtt, 99) * 1e6),
                        "max_joint_read_hz": float(max_rate),
                        **{f"poll_{r}hz_achieved_hz": float(1.0 / np.mean(i)) for r, i in steady.items()},
                        **{
                            f"poll_{r}hz_interval_p99_ms": float(np.percentile(i, 99) * 1e3)
                            for r, i in steady.items()
                        },
                        "spline_points_per_s": float(rate),
                    }
                )
                print(f"run {run + 1}/{args.runs}: " + ", ".join(f"{k} {v:.1f}" for k, v in runs[-1].items()))
        finally:
            process.terminate()
            process.wait(timeout=10)
    summary = {key: round(float(np.median([r[key] for r in runs])), 2) for key in runs[0]}
    result = {
        "benchmark": "hrss loopback (driver vs emulator)",
        "median_over_runs": summary,
        "runs": runs,
        "settings": {"runs": args.runs, "requests_per_run": args.requests, "poll_seconds": args.poll_seconds},
        "setup": "emulator in its own process (twin emulate), driver in this one, 127.0.0.1",
        "seeds": {"emulator_scene": 0},
    }
    write_result(args.out, result)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
