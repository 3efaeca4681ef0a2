"""Learning speed (the paper's Tables 3 and 5): training steps until grasp success over the last 200
grasp attempts reaches 80 %, per mask and number of objects, over several seeds.

    .venv/bin/python bench/bench_learning_speed.py --profile quick      # 10 objects, 3 seeds, 3 masks
    .venv/bin/python bench/bench_learning_speed.py --profile full       # 8/10/12/16 objects
    .venv/bin/python bench/bench_learning_speed.py --masks centre --objects 10 --seeds 0 --max-steps 600

Every run is a `twin train` run folder under --work (checkpointed each step, so an interrupted
benchmark resumes where it stopped); a run stops at max_steps or as soon as it reaches 80 %. When a
run ends its seed is added to its entry in bench/results/learning_speed.json:
{"mask", "objects", "seeds", "steps_to_80" (null = not reached within max_steps), "max_steps",
"backbone", "machine", "config"}; its curve goes to learning_speed_curves.json and all curves are
drawn in learning_speed.png. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from benchlib import file_lock, provenance, source_commit  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.learning.checkpoint import load_checkpoint  # noqa: E402
from twin.learning.config import LearningConfig  # noqa: E402
from twin.learning.curves import save_curves_by_group, steps_to_threshold  # noqa: E402
from twin.learning.simenv import SimTrainingEnv  # noqa: E402
from twin.learning.trainer import CHECKPOINT, Trainer, TrainSettings, TrainState  # noqa: E402

RESULTS_DIR = Path(__file__).resolve().parent / "results"
PROFILES = {"quick": {"objects": [10], "seeds": [0, 1, 2]},
            "full": {"objects": [8, 10, 12, 16], "seeds": [0, 1, 2]}}


def _load(path: Path, default):
    return json.loads(path.read_text()) if path.exists() else default


def _reached(trainer: Trainer) -> bool:
    return steps_to_threshold(trainer.state.grasp_steps, trainer.state.grasp_successes) is not None


def run_one(work: Path, mask: str, objects: int, seed: int, max_steps: int, config: LearningConfig,
            progress: bool) -> Trainer:
    run_dir = work / f"{mask}{'-clear' if config.clear_jaws else ''}-o{objects}-s{seed}"

    def make_env(settings: TrainSettings) -> SimTrainingEnv:
        return SimTrainingEnv(settings.cell, settings.seed, settings.camera_noise)

    if (run_dir / CHECKPOINT).exists():
        trainer = Trainer.resume(run_dir, make_env, steps=max_steps)
    else:
        settings = TrainSettings(scenario=f"random-{objects}", steps=max_steps, seed=seed)
        trainer = Trainer.new(run_dir, make_env, settings, config)
    if trainer.state.step < max_steps and not _reached(trainer):
        trainer.run(progress=progress, stop_when=_reached)
    return trainer


def record(results_dir: Path, config: LearningConfig, state: TrainState, objects: int, seed: int,
           max_steps: int, commit: str | None) -> int | None:
    """Add this run's seed (and the commit its code came from) to its (mask, objects, max_steps,
    config) entry; redraw the curves."""
    with file_lock(results_dir / "learning_speed.json"):
        return _record_locked(results_dir, config, state, objects, seed, max_steps, commit)


def _record_locked(results_dir: Path, config: LearningConfig, state: TrainState, objects: int, seed: int,
                   max_steps: int, commit: str | None) -> int | None:
    mask = config.mask
    steps = steps_to_threshold(state.grasp_steps, state.grasp_successes)
    results_path = results_dir / "learning_speed.json"
    entries = _load(results_path, [])
    key = {"mask": mask, "objects": objects, "max_steps": max_steps, "backbone": config.backbone}
    entry = next((e for e in entries if all(e.get(k) == v for k, v in key.items())
                  and e.get("config") == config.to_dict()), None)
    if entry is None:
        entry = {**key, "seeds": [], "steps_to_80": [], "commits": [], "machine": provenance(),
                 "config": config.to_dict()}
        entries.append(entry)
    entry.setdefault("commits", [None] * len(entry["seeds"]))
    if seed in entry["seeds"]:
        entry["steps_to_80"][entry["seeds"].index(seed)] = steps
        entry["commits"][entry["seeds"].index(seed)] = commit
    else:
        entry["seeds"].append(seed)
        entry["steps_to_80"].append(steps)
        entry["commits"].append(commit)
    reached = [s for s in entry["steps_to_80"] if s is not None]
    entry["mean"] = float(np.mean(reached)) if reached else None
    entry["std"] = float(np.std(reached)) if reached else None
    entry["reached"] = f"{len(reached)}/{len(entry['steps_to_80'])}"
    write_json_atomic(results_path, entries)

    curves_path = results_dir / "learning_speed_curves.json"
    curves = _load(curves_path, {})
    label = f"{mask} + clear jaws" if config.clear_jaws else mask
    curves[f"{label} o{objects} s{seed}"] = {"grasp_steps": state.grasp_steps,
                                             "successes": [int(s) for s in state.grasp_successes],
                                             "steps": state.step}
    write_json_atomic(curves_path, curves)
    save_curves_by_objects(results_dir / "learning_speed.png", curves)
    return steps


def save_curves_by_objects(path: Path, curves: dict[str, dict]) -> None:
    """The curves (keys "MASK oN sS") one panel per object count, one colour per mask."""
    groups: dict[tuple[str, int], list] = {}
    for name, curve in sorted(curves.items()):
        label, rest = name.rsplit(" o", 1)
        run = (curve["grasp_steps"], curve["successes"])
        groups.setdefault((label, int(rest.split(" s")[0])), []).append(run)
    save_curves_by_group(path, groups, "grasp success while training (bench_learning_speed; a line per seed)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    parser.add_argument("--masks", default="none,binary,centre")
    parser.add_argument("--objects", help="comma-separated counts (default: the profile's)")
    parser.add_argument("--seeds", help="comma-separated seeds (default: the profile's)")
    parser.add_argument("--max-steps", type=int, default=1000)
    parser.add_argument("--optimiser", default="adam")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--backbone", default="fast")
    parser.add_argument("--clear-jaws", action="store_true",
                        help="grasp only where the open jaws land on nothing (twin train --clear-jaws)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--work", type=Path, default=Path("/tmp/twin-bench-learning"))
    parser.add_argument("--results", type=Path, default=RESULTS_DIR)
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--import-run", type=Path, metavar="RUN_DIR",
                        help="record a finished `twin train` run (random-N scenario) instead of training")
    parser.add_argument("--commit", help="with --import-run: the commit the run was trained at")
    args = parser.parse_args()
    commit = args.commit if args.import_run else source_commit()  # the code this process runs
    if args.import_run:
        payload = load_checkpoint(args.import_run / CHECKPOINT)
        settings, state = TrainSettings(**payload["settings"]), TrainState(**payload["state"])
        objects = int(settings.scenario.removeprefix("random-"))
        steps = record(args.results, LearningConfig.from_dict(payload["config"]), state, objects,
                       settings.seed, settings.steps, commit)
        print(f"{args.import_run}: steps to 80 % = {steps} (ran {state.step} of max {settings.steps})")
        return 0
    torch.set_num_threads(args.threads)
    profile = PROFILES[args.profile]
    objects = [int(v) for v in args.objects.split(",")] if args.objects else profile["objects"]
    seeds = [int(v) for v in args.seeds.split(",")] if args.seeds else profile["seeds"]
    masks = [m.strip() for m in args.masks.split(",")]
    args.work.mkdir(parents=True, exist_ok=True)
    args.results.mkdir(parents=True, exist_ok=True)
    done = _load(args.results / "learning_speed.json", [])
    for n in objects:
        for seed in seeds:
            for mask in masks:
                config = LearningConfig(backbone=args.backbone, mask=mask, optimiser=args.optimiser,
                                        lr=args.lr, clear_jaws=args.clear_jaws)
                label = f"{mask} + clear jaws" if args.clear_jaws else mask
                if any(e["mask"] == mask and e["objects"] == n and e["max_steps"] == args.max_steps
                       and e.get("config") == config.to_dict() and seed in e["seeds"] for e in done):
                    print(f"{label} mask, {n} objects, seed {seed}: already in the results")
                    continue
                trainer = run_one(args.work, mask, n, seed, args.max_steps, config, not args.quiet)
                steps = record(args.results, trainer.policy.config, trainer.state, n, seed, args.max_steps,
                               commit)
                print(f"{label} mask, {n} objects, seed {seed}: steps to 80 % = {steps} "
                      f"(ran {trainer.state.step} of max {args.max_steps})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
