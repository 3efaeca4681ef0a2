"""How much work on one CPU slows the other on this machine: the loop's two kinds of work (a torch
training step on one thread, MuJoCo stepping of the cell) pinned to CPU 0, while CPU 1 is idle or
runs one of four neighbours pinned there: pure-Python arithmetic (busy), memory copies 20 % of the
time (duty), a process that only wakes every 8 ms (wakes; Rerun's batcher wakes ~100 times a
second in the sinks' process while it records), and one that wakes once a second (sparse). The
neighbours are spawned, not forked: a fork leaves the measuring process's memory copy-on-write,
which alone slowed its torch step ~10 %.

Why it matters: the viewer's sinks run in their own process so that they use the other core, not
the loop's. On a machine with independent cores that costs the loop nothing; if the two CPUs share
a physical core (sibling hardware threads on the host of a virtual machine) or the host slows one
when the other wakes, the sinks' mere activity costs the loop, whatever their priority. Not a test:
rounds in a shuffled order (seeded), medians, the ratio of each neighbour's median to idle's.
Writes bench/results/core_interference.json.

    .venv/bin/python bench/bench_core_interference.py [--rounds 6]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import random
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from benchlib import RESULTS_DIR, source_commit, write_result  # noqa: E402

NEIGHBOURS = ("idle", "busy", "duty", "wakes", "sparse")
LOOP_CPU, NEIGHBOUR_CPU = 0, 1


def neighbour(kind: str, ready: Any, stop: Any) -> None:
    """Runs on NEIGHBOUR_CPU until `stop`: one of the kinds of work the module docstring lists."""
    os.sched_setaffinity(0, {NEIGHBOUR_CPU})
    source = np.random.default_rng(0).random(2_000_000)  # 16 MB: more than a core's L2
    target = np.empty_like(source)
    total = 0
    ready.set()
    while not stop.is_set():
        if kind == "busy":
            for i in range(10_000):
                total += i * i
        elif kind in ("wakes", "sparse"):
            time.sleep(0.008 if kind == "wakes" else 1.0)
        else:
            started = time.perf_counter()
            while time.perf_counter() - started < 0.004:
                np.copyto(target, source)
            time.sleep(0.016)


def torch_training_step() -> Callable[[], float]:
    """One thread of torch: three forward + backward + Adam steps of the policy's network."""
    import torch

    from twin.learning.network import PushGraspNet

    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = PushGraspNet("fast")
    optimiser = torch.optim.Adam(net.parameters())
    color, depth = torch.rand(1, 3, 224, 224), torch.rand(1, 1, 224, 224)

    def run() -> float:
        started = time.perf_counter()
        for _ in range(3):
            loss = sum(q.mean() for q in net(color, depth).values())
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        return time.perf_counter() - started

    return run


def mujoco_steps() -> Callable[[], float]:
    """2000 physics steps of the cell with its objects."""
    import mujoco

    from twin.config import load_cell_config
    from twin.sim.world import SimWorld

    world = SimWorld(load_cell_config(None), seed=0)
    world.reset("static-medium", seed=0)

    def run() -> float:
        started = time.perf_counter()
        for _ in range(2000):
            mujoco.mj_step(world.model, world.data)
        return time.perf_counter() - started

    return run


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--samples", type=int, default=3, help="timings per neighbour per round")
    parser.add_argument("--seed", type=int, default=0, help="the rounds' order")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "core_interference.json")
    args = parser.parse_args()
    if args.rounds < 1 or args.samples < 1:
        parser.error(f"--rounds {args.rounds} --samples {args.samples}: expected at least 1 each")
    if os.cpu_count() is None or os.cpu_count() < 2:
        parser.error(f"needs 2 CPUs, this machine has {os.cpu_count()}")
    os.sched_setaffinity(0, {LOOP_CPU})
    workloads = {"torch_training_step": torch_training_step(), "mujoco_steps": mujoco_steps()}
    for run in workloads.values():
        run()  # warm-up: allocations, kernel selection
    spawn = multiprocessing.get_context("spawn")
    order_rng = random.Random(args.seed)
    times: dict[str, dict[str, list[float]]] = {name: {kind: [] for kind in NEIGHBOURS} for name in workloads}
    orders = []
    for round_index in range(args.rounds):
        order = list(NEIGHBOURS)
        order_rng.shuffle(order)
        orders.append(order)
        for kind in order:
            ready, stop = spawn.Event(), spawn.Event()
            process = None
            if kind != "idle":
                process = spawn.Process(target=neighbour, args=(kind, ready, stop), daemon=True)
                process.start()
                ready.wait(timeout=60)
                time.sleep(0.3)
            for name, run in workloads.items():
                times[name][kind].extend(run() for _ in range(args.samples))
            stop.set()
            if process is not None:
                process.join()
        print(f"round {round_index + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    results = {}
    for name, by_kind in times.items():
        idle = statistics.median(by_kind["idle"])
        results[name] = {kind: {"median_ms": round(1000 * statistics.median(values), 1),
                                "vs_idle": round(statistics.median(values) / idle - 1, 3)}
                         for kind, values in by_kind.items()}
        line = ", ".join(f"{kind} {entry['vs_idle']:+.1%}" for kind, entry in results[name].items()
                         if kind != "idle")
        print(f"{name}: idle {results[name]['idle']['median_ms']} ms; beside {line}")
    write_result(args.out, {"benchmark": "core_interference", "rounds": args.rounds,
                            "samples_per_round": args.samples, "seed": args.seed, "round_orders": orders,
                            "loop_cpu": LOOP_CPU, "neighbour_cpu": NEIGHBOUR_CPU, "results": results,
                            "commit": source_commit(), "command": " ".join(sys.argv)})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
