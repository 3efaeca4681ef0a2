"""Kinematics speed: FK per call, IK median and 99th percentile (cold from home and warm from nearby).

Not a test: prints a table and writes bench/results/kinematics.json with the machine, versions and
seeds. Each figure is the median over --repeats runs. Targets: FK < 10 us, IK median < 1 ms, p99 < 5 ms.
Wall-clock and thread CPU time are both recorded: on a shared machine (the load average is saved too)
preemption inflates the wall-clock tail, while CPU time is what the code itself costs.

    .venv/bin/python bench/bench_kinematics.py [--poses 1000] [--repeats 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from benchlib import RESULTS_DIR, write_result
from tqdm import tqdm

from twin.errors import UnreachableError
from twin.kinematics import Kinematics

RESULTS = RESULTS_DIR / "kinematics.json"
CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.thread_time}


def time_fk(kin: Kinematics, joints: np.ndarray, clock: Callable[[], float]) -> float:
    """Mean seconds per fk call (tcp frame) over all joint vectors."""
    start = clock()
    for q in joints:
        kin.fk(q, "tcp")
    return (clock() - start) / len(joints)


def time_ik(
    kin: Kinematics, targets: list[np.ndarray], seeds: list, clock: Callable[[], float]
) -> tuple[np.ndarray, int]:
    """Seconds per ik call (one per target) and how many raised."""
    times, failures = [], 0
    for target, seed in zip(targets, seeds, strict=True):
        start = clock()
        try:
            kin.ik(target, "tcp", q_current=seed)
        except UnreachableError:
            failures += 1
        times.append(clock() - start)
    return np.array(times), failures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()

    kin = Kinematics()
    rng = np.random.default_rng(args.seed)
    joints = rng.uniform(kin.lower, kin.upper, size=(args.poses, 6))
    targets = [kin.fk(q, "tcp") for q in joints]
    # warm: the arm is 5 deg (per joint, random sign) away from the answer, as between waypoints
    nearby = [np.clip(q + np.radians(5) * rng.choice([-1, 1], 6), kin.lower, kin.upper) for q in joints]
    cases = {"cold": [None] * len(targets), "warm": nearby}

    runs: dict[str, list[float]] = {}
    failures: dict[str, list[int]] = {name: [] for name in cases}
    load_before = os.getloadavg()
    for _ in tqdm(range(args.repeats), desc="bench kinematics", file=sys.stderr):
        for clock_name, clock in CLOCKS.items():
            runs.setdefault(f"fk_us_{clock_name}", []).append(1e6 * time_fk(kin, joints, clock))
            for name, seeds in cases.items():
                times, failed = time_ik(kin, targets, seeds, clock)
                runs.setdefault(f"ik_{name}_median_ms_{clock_name}", []).append(1e3 * float(np.median(times)))
                runs.setdefault(f"ik_{name}_p99_ms_{clock_name}", []).append(
                    1e3 * float(np.percentile(times, 99))
                )
                if clock_name == "wall":
                    failures[name].append(failed)

    medians = {key: float(np.median(values)) for key, values in runs.items()}
    result = {
        "benchmark": "kinematics",
        "medians": medians,
        "runs": runs,
        "ik_failures_per_run": failures,
        "poses": args.poses,
        "repeats": args.repeats,
        "seed": args.seed,
        "ik_seed_table_seed": 0,
        "cases": {
            "cold": "q_current=None (home seed); targets = tcp fk of uniform random joints in the limits",
            "warm": "q_current = the answer moved 5 deg per joint (random signs)",
        },
        "targets": {"fk_us": 10.0, "ik_median_ms": 1.0, "ik_p99_ms": 5.0},
        "load_average_before_after": [load_before, os.getloadavg()],
    }
    write_result(args.out, result)
    for key, value in medians.items():
        print(f"{key:>26}: {value:8.3f}")
    print(f"IK failures per run (cold, warm): {failures['cold']}, {failures['warm']}; wrote {args.out}")
    print(
        f"load average before/after: {load_before[0]:.1f} / {os.getloadavg()[0]:.1f} on {os.cpu_count()} cpus"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
