"""Speed of the learned policy: one decision (heightmaps -> masks + masked Q-maps for both
primitives at 16 rotations -> primitive) per backbone, and one training step of the default
backbone with the simulation included (decide + execute in MuJoCo + observe + label + backprop +
one replay sample; the per-step checkpoint is timed separately).

    .venv/bin/python bench/bench_decision.py [--repeats 30] [--train-steps 30] [--threads 1,2]

Medians over the repeats on real rendered heightmaps of the cell (random-10, camera noise on), for
each torch thread count (on a loaded 2-core machine one thread is faster than two: the second
thread waits for a core). The load average is recorded. Not a test: prints and saves
bench/results/decision.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from benchlib import provenance  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.learning.agent import LearnedPolicy, action_masks  # noqa: E402
from twin.learning.config import LearningConfig  # noqa: E402
from twin.learning.device import cpu_has_native_bf16, use_bf16  # noqa: E402
from twin.learning.network import PushGraspNet  # noqa: E402
from twin.learning.simenv import SimTrainingEnv  # noqa: E402
from twin.learning.trainer import Trainer, TrainSettings  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "decision.json"


def _median_ms(samples: list[float]) -> dict:
    array = np.asarray(samples) * 1000
    return {"median_ms": round(float(np.median(array)), 1),
            "p90_ms": round(float(np.percentile(array, 90)), 1),
            "min_ms": round(float(array.min()), 1), "runs": len(samples)}


def time_decisions(backbone: str, heightmaps, repeats: int, precision: str, threads: int) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    config = LearningConfig(backbone=backbone, precision=precision)
    policy = LearnedPolicy(PushGraspNet(backbone), config, np.random.default_rng(0), epsilon=0.0)
    policy.decide(heightmaps)  # warm-up (allocations, oneDNN kernel selection)
    totals, forwards, masks = [], [], []
    for _ in range(repeats):
        started = time.perf_counter()
        policy.q_maps(heightmaps)
        forwards.append(time.perf_counter() - started)
        started = time.perf_counter()
        action_masks(heightmaps, config.mask)
        masks.append(time.perf_counter() - started)
        started = time.perf_counter()
        policy.decide(heightmaps)
        totals.append(time.perf_counter() - started)
    precision_used = "bf16" if use_bf16(precision, policy.device) else "fp32"
    return {"backbone": backbone, "threads": threads, "precision": precision_used,
            "parameters": sum(p.numel() for p in policy.net.parameters()),
            "decision": _median_ms(totals), "q_forward": _median_ms(forwards), "masks": _median_ms(masks)}


def time_training_steps(steps: int, threads: int) -> dict:
    torch.set_num_threads(threads)
    with tempfile.TemporaryDirectory() as run_dir:
        settings = TrainSettings(scenario="random-10", steps=steps, seed=0, curve_every=10**9)
        config = LearningConfig(optimiser="adam", lr=1e-3)
        trainer = Trainer.new(Path(run_dir), lambda s: SimTrainingEnv(s.cell, s.seed, s.camera_noise),
                              settings, config)
        step_times, save_times, sim_times = [], [], []
        for _ in range(steps):
            started = time.perf_counter()
            row = trainer.train_step()
            step_times.append(time.perf_counter() - started)
            started = time.perf_counter()
            trainer.save()
            save_times.append(time.perf_counter() - started)
            sim_times.append(row["wall_s"])
        return {"backbone": "fast", "threads": threads, "steps": steps, "train_step": _median_ms(step_times),
                "checkpoint_save": _median_ms(save_times)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--densenet-repeats", type=int, default=5)
    parser.add_argument("--train-steps", type=int, default=30)
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    threads = [int(t) for t in args.threads.split(",")]
    env = SimTrainingEnv(seed=0)
    heightmaps = env.reset("random-10", seed=0).heightmaps
    results = {
        "bench": "decision", "seed": 0, "scenario": "random-10",
        "machine": {**provenance(), "native_bf16": cpu_has_native_bf16(),
                    "load_average_at_start": os.getloadavg()},
        "decisions": [time_decisions(backbone, heightmaps, repeats, args.precision, n)
                      for backbone, repeats in (("fast", args.repeats),
                                                ("densenet121", args.densenet_repeats))
                      for n in threads],
        "training": time_training_steps(args.train_steps, threads[0]),
        "targets": {"decision_median_ms": 100, "train_step_median_ms": 400},
        "command": " ".join(sys.argv),
    }
    results["machine"]["load_average_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, results)
    for entry in results["decisions"]:
        decision, forward, masks = (entry[k]["median_ms"] for k in ("decision", "q_forward", "masks"))
        print(f"decision {entry['backbone']:12s} {entry['precision']} {entry['threads']} thread(s): "
              f"{decision} ms median (Q forward {forward} ms, masks {masks} ms)")
    training = results["training"]
    print(f"training step (fast, sim included): {training['train_step']['median_ms']} ms median, "
          f"checkpoint {training['checkpoint_save']['median_ms']} ms; saved {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
