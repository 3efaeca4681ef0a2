"""What publishing joint states costs the loop itself: the simulated arm's CPU time for the same
motions with no states, with a recording's states (25 per simulated second, batched) and with a live
viewer's (one event each, at most 45 a wall second), handed to a callback that does nothing.

Not a test. The viewers' own work runs in another process (bench_viewer_steps measures the loop's
steps with it); this is the share that stays on the loop's thread, where a few microseconds
per physics step or per state add up: an action steps physics ~5000 times and takes ~120 states.
Each round moves the arm of a static-medium scene out and back (two 1.5-s trajectories) once per
setting, in an order shuffled anew each round (seeded), back to back with no pause (a pause lets
this virtual machine's CPU slow down, and the next timing with it). Figures: the median thread CPU
time per round, and the median over rounds of each setting's ratio to no states, with a bootstrap
90 % interval. Writes bench/results/arm_states.json with the machine, versions and seeds.

    MUJOCO_GL=egl .venv/bin/python bench/bench_arm_states.py [--rounds 30] [--seed 0] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from benchlib import RESULTS_DIR, bootstrap_median_interval, source_commit, write_result  # noqa: E402

from twin.config import load_cell_config  # noqa: E402
from twin.events import RECORDED_STATE_HZ  # noqa: E402
from twin.runtime import LIVE_STATE_HZ, RECORDED_STATE_BATCH  # noqa: E402
from twin.scenarios import get_scenario  # noqa: E402
from twin.sim.arm import SimArm  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402

RESULTS = RESULTS_DIR / "arm_states.json"
SWING = np.array([0.3, -0.2, 0.2, 0.3, 0.3, 0.5])  # radians, out from the park pose and back
WAYPOINTS = 30
MOTION_S = 1.5


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0, help="the scene and the rounds' order")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.rounds < 2:
        parser.error(f"--rounds {args.rounds}: expected at least 2")
    world = SimWorld(load_cell_config(None), seed=args.seed)
    world.reset(get_scenario("static-medium"), args.seed)
    states = [0]

    def count(event) -> None:
        states[0] += len(getattr(event, "times", [None]))

    arms = {
        "none": SimArm(world),
        "recording": SimArm(world, on_state=count, state_rate_hz=RECORDED_STATE_HZ,
                            state_batch=RECORDED_STATE_BATCH),
        "live": SimArm(world, on_state=count, state_rate_hz=RECORDED_STATE_HZ,
                       max_state_wall_hz=LIVE_STATE_HZ),
    }
    park = arms["none"].joint_positions()
    times = np.linspace(0.05, MOTION_S, WAYPOINTS)
    out, back = np.linspace(park, park + SWING, WAYPOINTS), np.linspace(park + SWING, park, WAYPOINTS)

    def round_trip(arm: SimArm) -> float:
        started = time.thread_time()
        arm.follow_trajectory(times, out)
        arm.follow_trajectory(times, back)
        return time.thread_time() - started

    for arm in arms.values():
        round_trip(arm)  # warm-up
    order_rng = random.Random(args.seed)
    cpu: dict[str, list[float]] = {name: [] for name in arms}
    published: dict[str, list[int]] = {name: [] for name in arms}
    for _ in range(args.rounds):
        for name in order_rng.sample(list(arms), len(arms)):
            states[0] = 0
            cpu[name].append(round_trip(arms[name]))
            published[name].append(states[0])
    figures_rng = random.Random(args.seed)
    results = {}
    for name, values in cpu.items():
        ratios = [value / base - 1.0 for value, base in zip(values, cpu["none"], strict=True)]
        low, high = bootstrap_median_interval(ratios, figures_rng)
        results[name] = {"median_cpu_ms": round(1000 * statistics.median(values), 2),
                         "states_per_round": statistics.median(published[name]),
                         "vs_none": round(statistics.median(ratios), 4),
                         "vs_none_interval_90": [round(low, 4), round(high, 4)]}
        entry = results[name]
        print(f"{name}: {entry['median_cpu_ms']} ms CPU per round trip, {entry['states_per_round']:.0f} "
              f"states; vs none {100 * entry['vs_none']:+.1f} % (90 % interval {100 * low:+.1f} .. "
              f"{100 * high:+.1f})")
    write_result(args.out, {"benchmark": "arm_states", "rounds": args.rounds, "seed": args.seed,
                           "motion_s": MOTION_S, "results": results, "commit": source_commit(),
                           "command": " ".join(sys.argv)})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
