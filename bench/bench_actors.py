"""`twin train --actors N`: executed actions per second and learner updates per second for 1 vs 2
simulated cells, side by side in one run; with --curve, the learning curve per executed action.

    .venv/bin/python bench/bench_actors.py                          # 60 actions each, seed 0
    .venv/bin/python bench/bench_actors.py --curve --seeds 0 1 2 --steps 1500   # hours of CPU

Throughput: for each seed, a fresh run with 1 cell (today's single loop, `twin train`) and one with
2 cells (Ray actors feeding one learner, `--actors 2`), in alternating order, --actions executed
actions each, the same learning settings (`--preset`, `--mask`, `--objects`). Rates are over the
steady part (from the first handled action to the last: Ray's and the cells' start-up excluded).
Also measured: the cells' time per action (observe, decide, act) and the learner's (label, record,
train, log, checkpoint), from which docs/distributed.md derives the expected scaling.

--curve: the same pair of runs for --steps actions per seed; grasp success against executed actions,
steps to 80 %, and success over actions 0-500 / 500-1000, so `--actors 2` can be checked not to learn
worse per action than `--actors 1`.

Results: bench/results/actors.json (throughput) or actors_curve.json (--curve), with the machine,
versions, seeds and commit. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from benchlib import RESULTS_DIR, source_commit, versions, write_result  # noqa: E402

from twin.distributed import RaySettings, connect  # noqa: E402
from twin.learning.config import preset  # noqa: E402
from twin.learning.curves import steps_to_threshold  # noqa: E402
from twin.learning.parallel import ActorSettings, ParallelTrainer  # noqa: E402
from twin.learning.simenv import SimTrainingEnv  # noqa: E402
from twin.learning.trainer import TRANSITIONS, Trainer, TrainSettings  # noqa: E402


def train(actors: int, seed: int, steps: int, work: Path, args: argparse.Namespace) -> dict:
    """One fresh run; per handled action, the time and the learner's update count."""
    config = preset(args.preset, mask=args.mask)
    settings = TrainSettings(scenario=f"random-{args.objects}", steps=steps, seed=seed,
                             curve_every=max(50, steps))
    run_dir = work / f"actors{actors}-s{seed}"
    if actors == 1:
        trainer = Trainer.new(run_dir, lambda s: SimTrainingEnv(s.cell, s.seed, s.camera_noise), settings,
                              config)
    else:
        trainer = ParallelTrainer.start(run_dir, settings, config,
                                        ActorSettings(actors, args.broadcast_every),
                                        RaySettings(threads_per_run=args.threads))
    marks: list[tuple[float, int]] = []

    def mark(t: Trainer) -> bool:
        marks.append((time.perf_counter(), t.learner.updates))
        return False

    started = time.perf_counter()
    trainer.run(progress=False, stop_when=mark)
    wall = time.perf_counter() - started
    rows = [json.loads(line) for line in (run_dir / TRANSITIONS).read_text().splitlines()]
    (t0, u0), (t1, u1) = marks[0], marks[-1]
    steady = t1 - t0
    if actors == 1:
        act = [row["wall_s"] for row in rows]  # the single loop's step: acting and learning in turn
        learner_per_action = None
    else:
        act = [row["act_s"] for row in rows]
        learner_per_action = trainer.learner_busy_s / len(rows)
    state = trainer.state
    return {
        "actors": actors, "seed": seed, "actions": len(rows), "wall_s": round(wall, 2),
        "startup_s": round(t0 - started, 2), "steady_s": round(steady, 2),
        "actions_per_s": round((len(marks) - 1) / steady, 4), "updates_per_s": round((u1 - u0) / steady, 4),
        "learner_updates": trainer.learner.updates,
        "median_step_or_act_s": round(statistics.median(act), 4),
        "learner_s_per_action": None if learner_per_action is None else round(learner_per_action, 4),
        "grasp_steps": state.grasp_steps, "grasp_successes": [int(s) for s in state.grasp_successes],
        "steps_to_80": steps_to_threshold(state.grasp_steps, state.grasp_successes),
        "episodes": state.episode,
    }


def success_between(result: dict, first: int, last: int) -> float | None:
    outcomes = [ok for step, ok in zip(result["grasp_steps"], result["grasp_successes"], strict=True)
                if first <= step < last]
    return sum(outcomes) / len(outcomes) if outcomes else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--actions", type=int, default=60, help="executed actions per run (throughput)")
    parser.add_argument("--curve", action="store_true", help="learning curves over --steps instead")
    parser.add_argument("--steps", type=int, default=1500, help="executed actions per run with --curve")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--objects", type=int, default=10)
    parser.add_argument("--preset", default="twin", choices=("twin", "paper"))
    parser.add_argument("--mask", default="centre")
    parser.add_argument("--broadcast-every", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads of the learner and of each cell")
    parser.add_argument("--work", type=Path, help="run folders (default: a temporary folder)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    work = args.work or Path(tempfile.mkdtemp(prefix="twin-bench-actors-"))
    steps = args.steps if args.curve else args.actions
    connect(RaySettings(threads_per_run=args.threads), cpus=2 * args.threads)  # its start-up, once, first
    runs = []
    for i, seed in enumerate(args.seeds):
        for actors in ((1, 2) if i % 2 == 0 else (2, 1)):  # alternate which goes first
            result = train(actors, seed, steps, work, args)
            if not args.curve:
                result.pop("grasp_steps")
                result.pop("grasp_successes")
            else:
                result["success_0_500"] = success_between(result, 0, 500)
                result["success_500_1000"] = success_between(result, 500, 1000)
            runs.append(result)
            print(f"seed {seed}, {actors} cell(s): {result['actions_per_s']:.2f} actions/s, "
                  f"{result['updates_per_s']:.2f} learner updates/s over {result['steady_s']:.0f} s "
                  f"(start-up {result['startup_s']:.0f} s); steps to 80 % {result['steps_to_80']}",
                  flush=True)
    summary = {}
    for actors in (1, 2):
        mine = [r for r in runs if r["actors"] == actors]
        summary[f"actors_{actors}"] = {
            "actions_per_s": statistics.median(r["actions_per_s"] for r in mine),
            "updates_per_s": statistics.median(r["updates_per_s"] for r in mine),
            "median_step_or_act_s": statistics.median(r["median_step_or_act_s"] for r in mine)}
    summary["learner_s_per_action"] = statistics.median(r["learner_s_per_action"] for r in runs
                                                        if r["actors"] == 2)
    speedup = summary["actors_2"]["actions_per_s"] / summary["actors_1"]["actions_per_s"]
    summary["speedup_actions"] = round(speedup, 3)
    out = args.out or RESULTS_DIR / ("actors_curve.json" if args.curve else "actors.json")
    write_result(out, {
        "bench": "actors_curve" if args.curve else "actors", "commit": source_commit(),
        "seeds": args.seeds, "steps_per_run": steps, "objects": args.objects, "preset": args.preset,
        "mask": args.mask, "broadcast_every": args.broadcast_every, "threads": args.threads,
        "ray": versions("ray").get("ray"), "summary": summary, "runs": runs,
        "command": " ".join(["bench/bench_actors.py", *sys.argv[1:]]),
    })
    print(f"1 cell: {summary['actors_1']['actions_per_s']:.2f} actions/s; 2 cells: "
          f"{summary['actors_2']['actions_per_s']:.2f} actions/s (x{summary['speedup_actions']}); "
          f"learner {summary['learner_s_per_action']:.3f} s per action -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
