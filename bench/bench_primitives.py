"""Primitive speed on the simulated cell: wall time to plan and to execute (physics included) one
grasp or push, the observation after it, the real-time factor of execution, and peak memory.

Not a test: it runs the heuristic policy on --scenario for --episodes episodes (seeds seed, seed+1,
...), --repeats times, prints medians (over all primitives and per run: the machine is shared, so
the load average is recorded too) and writes bench/results/primitives.json (machine, versions, seeds).
Target (issue 3): one primitive executed under 250 ms wall median; under 500 MB RSS.

    MUJOCO_GL=egl .venv/bin/python bench/bench_primitives.py [--scenario A,B] [--episodes 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_text_atomic  # noqa: E402
from twin.config import load_cell_config  # noqa: E402
from twin.env import CellEnv  # noqa: E402
from twin.kinematics import Kinematics  # noqa: E402
from twin.policies import make_policy  # noqa: E402
from twin.scenarios import get_scenario  # noqa: E402
from twin.sim.arm import SimArm  # noqa: E402
from twin.sim.camera import SimCamera  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "primitives.json"


def run(scenario: str, episodes: int, seed: int, max_actions: int) -> list[dict]:
    """One row per executed (not refused) action of `scenario`."""
    config = load_cell_config()
    world = SimWorld(config, seed=seed)
    env = CellEnv(SimArm(world), SimCamera(world, noise=True, seed=seed), config,
                  Kinematics(config.robot.tcp_offset), world)
    policy = make_policy("heuristic")
    rows = []
    with tqdm(total=episodes * max_actions, desc="actions", unit="action") as progress:
        for episode in range(episodes):
            observation = env.reset(get_scenario(scenario), seed + episode)
            for _ in range(max_actions):
                decision = policy.decide(observation.heightmaps)
                started = time.perf_counter()
                result = env.step(decision.primitive)
                step_wall = time.perf_counter() - started
                outcome = result.outcome
                progress.update()
                if not outcome.refused:
                    execute = outcome.info["execute_wall_s"]
                    rows.append({
                        "scenario": scenario, "episode": episode, "kind": outcome.primitive.kind,
                        "success": outcome.success,
                        "plan_ms": 1e3 * outcome.info["plan_wall_s"], "execute_ms": 1e3 * execute,
                        "step_ms": 1e3 * step_wall, "sim_s": outcome.sim_time,
                        "real_time_factor": outcome.sim_time / execute,
                    })
                observation = result.observation
                if result.done:
                    break
    return rows


def _median(rows: list[dict], key: str, kind: str | None = None) -> float | None:
    values = [r[key] for r in rows if kind is None or r["kind"] == kind]
    return float(np.median(values)) if values else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="static-medium,packed-cubes-3x3",
                        help="comma-separated (a packed scene makes the heuristic push)")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-actions", type=int, default=12, help="per episode")
    parser.add_argument("--repeats", type=int, default=3, help="whole runs with the same seeds")
    args = parser.parse_args()
    load_before = os.getloadavg()
    runs = []
    for repeat in range(args.repeats):
        runs.append([row for name in args.scenario.split(",")
                     for row in run(name, args.episodes, args.seed, args.max_actions)])
        for row in runs[-1]:
            row["repeat"] = repeat
    run_medians = [_median(r, "plan_ms") + _median(r, "execute_ms") for r in runs]
    rows = [row for r in runs for row in r]
    summary = {"actions": len(rows), "primitive_ms_median_per_run": run_medians,
               "primitive_ms_best_run": min(run_medians)}
    for kind in (None, "grasp", "push"):
        label = kind or "all"
        summary[label] = {key: _median(rows, key, kind) for key in
                          ("plan_ms", "execute_ms", "step_ms", "sim_s", "real_time_factor")}
        summary[label]["count"] = sum(1 for r in rows if kind is None or r["kind"] == kind)
    summary["primitive_ms_median"] = _median(rows, "plan_ms") + _median(rows, "execute_ms")
    summary["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report = {
        "benchmark": "primitives",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "scenario": args.scenario,
        "episodes": args.episodes,
        "repeats": args.repeats,
        "seeds": [args.seed + i for i in range(args.episodes)],
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "load_average_before": load_before,
                    "load_average_after": os.getloadavg()},
        "versions": {"python": platform.python_version(), "mujoco": mujoco.__version__,
                     "numpy": np.__version__},
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "summary": summary,
        "rows": rows,
    }
    write_text_atomic(RESULTS, json.dumps(report, indent=1))  # no final newline, as the committed file
    print(f"{len(rows)} primitives on {args.scenario} (load average {load_before[0]:.1f}):")
    for label in ("all", "grasp", "push"):
        s = summary[label]
        if s["count"]:
            print(f"  {label:5s} n={s['count']:3d}  plan {s['plan_ms']:6.1f} ms  "
                  f"execute {s['execute_ms']:6.1f} ms  "
                  f"step incl. observe {s['step_ms']:6.1f} ms  sim {s['sim_s']:.2f} s  "
                  f"real-time x{s['real_time_factor']:.0f}")
    print(f"  one primitive (plan + execute) median {summary['primitive_ms_median']:.1f} ms over all runs; "
          f"per run {', '.join(f'{m:.0f}' for m in run_medians)} ms; "
          f"peak RSS {summary['peak_rss_mb']:.0f} MB")
    print(f"  written {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
