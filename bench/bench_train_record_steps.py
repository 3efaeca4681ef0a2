"""What recording a training run costs each training step, measured step by step: two identical
trainers in one process (same settings and seed, one torch thread, as the shipped model was
trained) take their steps in turn, one publishing to the recorder and one silent, in an order drawn
anew for every step.

Not a test. Whole runs compared (30 steps, seconds apart) said little: this machine's speed drifts
by more than the 5 % target (issue 5) over seconds. Here a pair is the two
trainers' step k (the policy's decision, the env step, the learner's update, the checkpoint
written), back to back. The trainers stay identical: each has the process's global random states
(torch, numpy, random) of its own, swapped in around its steps, and a pair whose log rows differ is
reported and ends the bench. Silent means: no bus (nothing published) and the sinks' process stopped
(SIGSTOP), so its work on the recorded steps' events waits for the next recorded step, as in a run
it overlaps the next step. The two share one heap (see bench_viewer_steps). Figures: the median of the
pairs' step-time ratios with a bootstrap 90 % interval, the ratio of the arms' totals, and the same
for the trainer thread's CPU. Results in bench/results/train_record_steps.json: every run's figures
(not its samples).

    MUJOCO_GL=egl .venv/bin/python bench/bench_train_record_steps.py [--pairs 100] [--seed N] [--aa]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from bench_viewer_steps import CHILD_GONE, GatedBus, figures_of, side_threads_cpu_s, stopped  # noqa: E402
from benchlib import RESULTS_DIR, file_lock, provenance, source_commit, stat_cpu_s  # noqa: E402
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.learning.config import LearningConfig  # noqa: E402
from twin.learning.simenv import SimTrainingEnv  # noqa: E402
from twin.learning.trainer import Trainer, TrainSettings  # noqa: E402
from viewer.sink import SinkRequest  # noqa: E402
from viewer.sinks import start_sinks  # noqa: E402

RESULTS = RESULTS_DIR / "train_record_steps.json"
ARMS = ("recorded", "silent")
SAME_ROW = ("step", "episode", "kind", "row", "col", "rotation", "reward", "success", "loss", "done")


class GlobalRandom:
    """One trainer's share of the process's global random states, swapped in while it steps."""

    def __init__(self) -> None:
        self._states = (torch.get_rng_state(), np.random.get_state(), random.getstate())

    @contextlib.contextmanager
    def active(self):
        others = (torch.get_rng_state(), np.random.get_state(), random.getstate())
        torch.set_rng_state(self._states[0])
        np.random.set_state(self._states[1])
        random.setstate(self._states[2])
        try:
            yield
        finally:
            self._states = (torch.get_rng_state(), np.random.get_state(), random.getstate())
            torch.set_rng_state(others[0])
            np.random.set_state(others[1])
            random.setstate(others[2])


def new_trainer(folder: Path, name: str, settings: TrainSettings) -> tuple[Trainer, GlobalRandom]:
    """A fresh training run as `twin train` starts it (Trainer.new seeds the global states)."""
    trainer = Trainer.new(folder / name, lambda s: SimTrainingEnv(s.cell, s.seed, s.camera_noise), settings,
                          LearningConfig())
    return trainer, GlobalRandom()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=100, help="training steps taken by both trainers")
    parser.add_argument("--seed", type=int, default=0, help="the training seed; also the order's")
    parser.add_argument("--aa", action="store_true",
                        help="an A/A check: the recording trainer silent too (what the bench itself reads)")
    args = parser.parse_args()
    if args.pairs < 10:
        parser.error(f"--pairs {args.pairs}: expected at least 10")
    commit = source_commit()
    torch.set_num_threads(1)
    settings = TrainSettings(scenario="random-10", steps=args.pairs + 1, seed=args.seed)
    rng, pairs, diverged = random.Random(args.seed), [], None
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        trainers = dict(zip(ARMS, (new_trainer(folder, arm, settings) for arm in ARMS), strict=True))
        recording_trainer = trainers["recorded"][0]
        bus = GatedBus()
        request = SinkRequest(record=str(folder / "train.rrd"), properties={"command": "bench"})
        sinks = start_sinks(request, bus, None, recording_trainer.env.world)
        recording_trainer.bus = None if args.aa else bus
        child_stat = f"/proc/{sinks[0].pid}/stat"
        try:
            for _ in tqdm(range(args.pairs), desc="pairs"):
                pair, rows = {}, {}
                for arm in rng.sample(ARMS, 2):
                    trainer, global_random = trainers[arm]
                    quiet = arm == "silent" or args.aa
                    with stopped(sinks[0].pid) if quiet else contextlib.nullcontext(), global_random.active():
                        child, side = stat_cpu_s(child_stat), side_threads_cpu_s()
                        wall, cpu = time.perf_counter(), time.thread_time()
                        rows[arm] = trainer.train_step()
                        trainer.save()
                        pair[arm] = {"wall_s": time.perf_counter() - wall, "cpu_s": time.thread_time() - cpu,
                                     "child_cpu_s": stat_cpu_s(child_stat) - child,
                                     "side_cpu_s": side_threads_cpu_s() - side}
                    if not sinks[0].alive:
                        raise SystemExit(CHILD_GONE)
                if any(rows["recorded"][key] != rows["silent"][key] for key in SAME_ROW):
                    diverged = rows["recorded"]["step"]
                    break
                pairs.append({"fed": pair["recorded"], "silent": pair["silent"]})
        finally:
            for sink in sinks:
                sink.close()
    if len(pairs) < 10:
        raise SystemExit(f"the trainers differed at step {diverged}: too few pairs to report")
    figures = figures_of(pairs, random.Random(args.seed))
    wall, cpu = figures["wall"], figures["cpu"]
    entry = {"seed": args.seed, "pairs": len(pairs), "diverged_at_step": diverged, "aa": args.aa,
             "scenario": settings.scenario, "torch_threads": 1, "figures": figures,
             "meets_target": max(wall["median_overhead"], wall["total_overhead"]) < 0.05,
             "commit": commit, **provenance(),
             "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    with file_lock(RESULTS):
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"runs": []}
        results["runs"].append(entry)
        write_json_atomic(RESULTS, results)
    label = "A/A (both silent)" if args.aa else "recorded vs silent"
    print(f"training steps, {label} over {len(pairs)} pairs"
          f"{'' if diverged is None else f' (the trainers differed at step {diverged})'}: wall "
          f"{100 * wall['median_overhead']:+.1f} % (90 % interval {100 * wall['interval_90'][0]:+.1f} .. "
          f"{100 * wall['interval_90'][1]:+.1f}), totals {100 * wall['total_overhead']:+.1f} %; trainer CPU "
          f"{100 * cpu['median_overhead']:+.1f} %; silent step {1000 * figures['silent_wall_s']:.0f} ms, "
          f"sinks' process {1000 * figures['child_cpu_per_fed_s']:.0f} ms CPU per recorded step; "
          f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
