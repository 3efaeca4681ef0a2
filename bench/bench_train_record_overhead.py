"""Overhead of recording a training run: `twin train` wall time per training step with `--record`
against the same training without it. Target (issue 5): under 5 % of step time.

Not a test. For --repeats rounds, trains a fresh run of --steps steps (seed --seed, one torch
thread, as the shipped model was trained) twice, with and without a Rerun recording, in an order
shuffled anew each round (seeded by --seed), through `twin.cli.main` exactly as `twin train` does.
The clocks are noted after every training step; the figure is the wall time per step from the
end of the first step to the end of the last (the first holds the recorder's start-up and torch's
warm-up). Reported: the ratio of the medians over the rounds, and the median of each round's ratio
with a bootstrap 90 % interval; CPU per step of the trainer's thread and of the sinks' process.
Writes bench/results/train_record_overhead.json with machine, load, versions and seeds.

    MUJOCO_GL=egl .venv/bin/python bench/bench_train_record_overhead.py [--repeats 12] [--steps 30]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from benchlib import (  # noqa: E402
    bootstrap_median_interval,
    machine_info,
    source_commit,
    stat_cpu_s,
    versions,
    viewer_child_stat,
)
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.cli import main as twin_main  # noqa: E402
from twin.learning.trainer import Trainer  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "train_record_overhead.json"
MODES = ("off", "recorded")


@contextlib.contextmanager
def step_clock(marks: list[tuple[float, float, float]]) -> Iterator[None]:
    """While the block runs, note (wall, trainer-thread CPU, sinks' process CPU) after every
    Trainer.train_step."""
    original = Trainer.train_step
    child: list[str | None] = []

    def timed_step(trainer: Trainer) -> dict:
        result = original(trainer)
        if not child:  # found once, before the first step's clocks
            child.append(viewer_child_stat())
        marks.append((time.perf_counter(), time.thread_time(), stat_cpu_s(child[0]) if child[0] else 0.0))
        return result

    Trainer.train_step = timed_step  # type: ignore[method-assign]
    try:
        yield
    finally:
        Trainer.train_step = original  # type: ignore[method-assign]


def train_once(folder: Path, steps: int, seed: int, record: bool) -> dict:
    """One `twin train` of `steps` steps; per-step figures from the end of step 1 to the last."""
    run_dir = folder / f"run_{time.monotonic_ns()}"
    argv = ["train", "--steps", str(steps), "--seed", str(seed), "--threads", "1", "--out", str(run_dir),
            "--quiet"]
    if record:
        argv += ["--record", str(run_dir) + ".rrd"]
    marks: list[tuple[float, float, float]] = []
    with step_clock(marks), contextlib.redirect_stdout(io.StringIO()):
        code = twin_main(argv)
    if code != 0 or len(marks) < 2:
        raise RuntimeError(f"twin train {' '.join(argv)} ended with {code} after {len(marks)} steps")
    first, last = marks[0], marks[-1]
    intervals = len(marks) - 1
    wall, trainer_cpu, child_cpu = ((b - a) / intervals for a, b in zip(first, last, strict=True))
    return {"wall_per_step_s": wall, "trainer_cpu_per_step_s": trainer_cpu, "child_cpu_per_step_s": child_cpu,
            "steps": len(marks)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=12)
    parser.add_argument("--steps", type=int, default=30, help="training steps per run")
    parser.add_argument("--seed", type=int, default=0, help="the training seed and the rounds' order")
    args = parser.parse_args()
    order_rng = random.Random(args.seed)
    runs: dict[str, list[dict]] = {mode: [] for mode in MODES}
    orders: list[list[str]] = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as name, tqdm(total=len(MODES) * args.repeats, desc="runs") as bar:
        folder = Path(name)
        train_once(folder, 3, args.seed, record=True)  # warm caches (GL, meshes, imports)
        for _ in range(args.repeats):
            orders.append(order_rng.sample(MODES, len(MODES)))
            for mode in orders[-1]:
                runs[mode].append(train_once(folder, args.steps, args.seed, record=mode == "recorded"))
                bar.update()
    medians = {mode: {key: statistics.median(r[key] for r in results)
                      for key in ("wall_per_step_s", "trainer_cpu_per_step_s", "child_cpu_per_step_s")}
               for mode, results in runs.items()}
    overhead = medians["recorded"]["wall_per_step_s"] / medians["off"]["wall_per_step_s"] - 1.0
    paired = sorted(r["wall_per_step_s"] / o["wall_per_step_s"] - 1.0
                    for r, o in zip(runs["recorded"], runs["off"], strict=True))
    low, high = bootstrap_median_interval(paired, random.Random(args.seed))
    result = {
        "benchmark": "train_record_overhead",
        "target": "recorder overhead < 5 % of training step time (wall per step)",
        "steps_per_run": args.steps, "seed": args.seed, "repeats": args.repeats, "round_orders": orders,
        "measured": "from the end of the first training step to the end of the last",
        "medians": medians, "wall_overhead": overhead,
        "paired_wall_overhead": {"median": statistics.median(paired), "interval_90": [low, high],
                                 "min": paired[0], "max": paired[-1]},
        "meets_target": overhead < 0.05 and statistics.median(paired) < 0.05,
        "runs": runs, "commit": source_commit(),
        "machine": {**machine_info(), "load_average_before": load_before, "load_average": os.getloadavg()},
        "versions": versions(),
        "notes": "twin train --threads 1 (the shipped model's setting); the recorder runs in the sinks'"
                 " process (viewer.process_host), fed by the trainer's EventBus.",
    }
    write_json_atomic(RESULTS, result)
    off, recorded = (medians[mode]["wall_per_step_s"] for mode in MODES)
    print(f"wall per training step, median over {args.repeats} rounds: off {off * 1000:.0f} ms, recorded "
          f"{recorded * 1000:.0f} ms -> {100 * overhead:+.1f} %, "
          f"paired {100 * statistics.median(paired):+.1f} % "
          f"(90 % interval {100 * low:+.1f} .. {100 * high:+.1f}); sinks' process "
          f"{medians['recorded']['child_cpu_per_step_s'] * 1000:.0f} ms CPU/step; target < 5 %: "
          f"{'met' if result['meets_target'] else 'NOT met'}")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
