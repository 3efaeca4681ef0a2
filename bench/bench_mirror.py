"""Twin mirroring on loopback: how often the MuJoCo twin is updated from the arm's joints, and how far
behind it is, while the emulated arm moves.

Two figures per run, both against the controller emulator in its own process (`twin emulate`):
- push: the driver's own 100 Hz joint poller feeds the mirror (what `twin run --mode real` does);
  lag = joint reply received -> twin updated.
- poll: the mirror asks the controller itself (a GetActualPosition round trip per update); lag =
  request sent -> twin updated, which includes the whole round trip.
Targets: >= 100 Hz and lag < 20 ms. Medians over --runs runs of --seconds each.

    .venv/bin/python bench/bench_mirror.py [--runs 5] [--seconds 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from benchlib import RESULTS_DIR, write_result

from twin.config import load_cell_config
from twin.real.hrss_robot import HRSSRobot
from twin.real.mirror import TwinMirror
from twin.sim.world import SimWorld


def free_ports(count: int) -> list[int]:
    sockets = [socket.socket() for _ in range(count)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def one_run(mode: str, ports: list[int], seconds: float, world: SimWorld) -> dict:
    config = load_cell_config()
    config = dataclasses.replace(config, safety=dataclasses.replace(config.safety, max_override_pct=100))
    faults: list[str] = []
    mirror_box: dict = {}
    def forward(q: np.ndarray, measured_at: float) -> None:
        if mode == "push" and "m" in mirror_box:  # the poller starts at connect(), before the mirror
            mirror_box["m"].push(q, measured_at)

    robot = HRSSRobot.from_config("127.0.0.1", config, ports[:3], override_pct=100, on_joints=forward)
    robot.connect()
    read = (lambda: np.radians(robot.client.joints_deg())) if mode == "poll" else None
    mirror = TwinMirror(world.model, world.data, world.arm_qpos_adr, faults.append, read_joints=read,
                        rate_hz=200.0)
    mirror_box["m"] = mirror
    mirror.start()
    robot.enable()
    park, home = np.radians(config.robot.park_deg), np.radians(config.robot.home_deg)
    end = time.monotonic() + seconds
    target = home
    while time.monotonic() < end:  # keep the arm moving while the mirror runs
        robot.move_to(target)
        target = park if target is home else home
    stats = mirror.stats()
    mirror.stop()
    robot.close()
    return {"rate_hz": stats.rate_hz, "lag_p50_ms": stats.lag_p50_ms, "lag_p99_ms": stats.lag_p99_ms,
            "faults": faults}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "mirror.json")
    args = parser.parse_args()
    ports = free_ports(4)
    emulator = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "emulate", "--port", str(ports[0]), "--event-port", str(ports[1]),
         "--file-port", str(ports[2]), "--camera-port", str(ports[3]), "--seed", "0"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", ports[0]), timeout=0.5).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise SystemExit("the emulator did not start") from None
                time.sleep(0.2)
        world = SimWorld(load_cell_config(), seed=0)
        results = {}
        for mode in ("push", "poll"):
            runs = [one_run(mode, ports, args.seconds, world) for _ in range(args.runs)]
            results[mode] = {
                "median_rate_hz": float(np.median([r["rate_hz"] for r in runs])),
                "median_lag_p50_ms": float(np.median([r["lag_p50_ms"] for r in runs])),
                "median_lag_p99_ms": float(np.median([r["lag_p99_ms"] for r in runs])),
                "runs": runs,
            }
            summary = results[mode]
            print(f"{mode}: {summary['median_rate_hz']:.0f} Hz, "
                  f"lag p50 {summary['median_lag_p50_ms']:.2f} ms, p99 {summary['median_lag_p99_ms']:.2f} ms "
                  f"(medians of {args.runs} runs)", flush=True)
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
    path = write_result(args.out, {"runs": args.runs, "seconds_per_run": args.seconds, "seeds": {"scene": 0},
                                   "targets": {"rate_hz": 100, "lag_ms": 20}, "results": results})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
