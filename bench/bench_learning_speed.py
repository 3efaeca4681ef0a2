"""Learning speed (the paper's Tables 3 and 5), measured against learning switched off.

For each mask, object count and seed: a `twin train` run from scratch until grasp success over the
last 200 grasp attempts reaches 80 % (and at least --min-steps, so the 500-1000 window is there), or
--max-steps; and the same configuration with learning off (learning rate 0, same seed) for
--untrained-grasps grasp attempts. A configuration whose untrained success is already near 80 % is
a prior, not learning: its entry says so.

    .venv/bin/python bench/bench_learning_speed.py --masks centre --objects 10 --seeds 0,1,2
    .venv/bin/python bench/bench_learning_speed.py --preset paper --masks centre --seeds 0
    .venv/bin/python bench/bench_learning_speed.py --set augment=false --masks centre --seeds 0,1,2
    .venv/bin/python bench/bench_learning_speed.py --table     # the results as the README's table

Every run is a run folder under --work (checkpointed each step: an interrupted benchmark resumes
where it stopped). The runs (trained and learning off, per mask, object count and seed) are
independent: by default they are Ray tasks on a local Ray started here with as many workers as fit
the cores (--threads each), `--ray-address ADDR` spreads them over a cluster (docs/distributed.md),
`--workers 1` (or Ray not installed) runs them one after another here. This process alone writes the
results, as runs finish. Each finished seed goes into its entry of bench/results/learning_speed.json:
{"mask", "objects", "preset", "config", "max_steps", "seeds", "steps_to_80" (null: not reached),
"untrained_grasp_success", "success_0_500", "success_500_1000", "median_steps_to_80", "reached",
"prior", "commits", "machine"}; curves go to learning_speed_curves.json and are drawn, trained solid
and untrained dashed, in learning_speed.png. Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from benchlib import file_lock, provenance, source_commit  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.distributed import RaySettings, run_all  # noqa: E402
from twin.errors import TwinError  # noqa: E402
from twin.learning.config import PRESETS, LearningConfig, preset  # noqa: E402
from twin.learning.curves import THRESHOLD, save_curves_by_group, steps_to_threshold  # noqa: E402
from twin.learning.simenv import SimTrainingEnv  # noqa: E402
from twin.learning.trainer import CHECKPOINT, Trainer, TrainSettings, TrainState  # noqa: E402

RESULTS_DIR = Path(__file__).resolve().parent / "results"
PRIOR_LEVEL = 0.7  # untrained grasp success at or above this: the configuration is a prior


def _load(path: Path, default):
    return json.loads(path.read_text()) if path.exists() else default


def config_id(config: LearningConfig) -> str:
    return _raw_config_id(config.to_dict())


def _raw_config_id(config: dict) -> str:
    """The id of a config as it was recorded (one recorded before a setting existed lacks its key)."""
    return hashlib.sha1(json.dumps(config, sort_keys=True).encode()).hexdigest()[:8]


@dataclass(frozen=True)
class SweepSettings:
    """One learning-speed sweep: every mask x object count x seed, trained and with learning off."""

    preset: str = "twin"
    overrides: tuple[tuple[str, object], ...] = ()
    masks: tuple[str, ...] = ("none", "binary", "centre")
    objects: tuple[int, ...] = (10,)
    seeds: tuple[int, ...] = (0, 1, 2)
    max_steps: int = 2500
    min_steps: int = 1000
    untrained_grasps: int = 100
    work: Path = Path("/tmp/twin-bench-learning")
    results: Path = RESULTS_DIR
    progress: bool = True


@dataclass(frozen=True)
class RunJob:
    """One run of the sweep: a Ray task, or a call on the serial path."""

    work: Path
    config: LearningConfig
    objects: int
    seed: int
    max_steps: int
    trained: bool  # False: learning off (lr 0), stopped after untrained_grasps attempts
    min_steps: int
    untrained_grasps: int
    progress: bool


def train_job(job: RunJob) -> TrainState:
    """Train (or resume) one run to its stopping rule; its loop counters are all the results need."""
    def trained_enough(trainer: Trainer) -> bool:
        state = trainer.state
        reached = steps_to_threshold(state.grasp_steps, state.grasp_successes) is not None
        return state.step >= job.min_steps and reached

    def grasped_enough(trainer: Trainer) -> bool:
        return len(trainer.state.grasp_successes) >= job.untrained_grasps

    stop_when = trained_enough if job.trained else grasped_enough
    return run_one(job.work, job.config, job.objects, job.seed, job.max_steps, stop_when, job.progress).state


def sweep(settings: SweepSettings, ray: RaySettings) -> list[dict]:
    """Every run of the sweep (serially or as Ray tasks); each finished (trained, untrained) pair is
    recorded here as soon as both are in. Returns the entries recorded, in the order they were."""
    commit = source_commit()
    settings.work.mkdir(parents=True, exist_ok=True)
    settings.results.mkdir(parents=True, exist_ok=True)
    min_steps = min(settings.min_steps, settings.max_steps)
    work = settings.work.resolve()  # a worker on another machine has another working directory
    jobs: list[RunJob] = []
    for n in settings.objects:
        for seed in settings.seeds:
            for mask in settings.masks:
                config = preset(settings.preset, **{**dict(settings.overrides), "mask": mask})
                untrained = dataclasses.replace(config, lr=0.0)
                for trained in (False, True):  # the serial order of before: learning off first
                    jobs.append(RunJob(work, config if trained else untrained, n, seed,
                                       settings.max_steps, trained, min_steps, settings.untrained_grasps,
                                       settings.progress))
    finished: dict[tuple[str, int, int, bool], TrainState] = {}
    recorded: list[dict] = []

    def on_done(job: RunJob, state: TrainState) -> None:
        finished[(job.config.mask, job.objects, job.seed, job.trained)] = state
        pair = [finished.get((job.config.mask, job.objects, job.seed, t)) for t in (True, False)]
        if None in pair:
            return
        trained, untrained = pair
        config = preset(settings.preset, **{**dict(settings.overrides), "mask": job.config.mask})
        entry = record(settings.results, settings.preset, config, job.objects, job.seed, settings.max_steps,
                       trained, untrained, commit)
        recorded.append(entry)
        index = entry["seeds"].index(job.seed)
        print(f"{config.mask} mask, {job.objects} objects, seed {job.seed}: steps to 80 % = "
              f"{entry['steps_to_80'][index]} (ran {trained.step} of max {settings.max_steps}); "
              f"learning off: grasp success {entry['untrained_grasp_success'][index]:.0%} over "
              f"{entry['untrained_grasp_attempts'][index]} attempts; threshold {THRESHOLD:.0%}", flush=True)

    run_all(train_job, jobs, ray, on_done)
    return recorded


def run_one(work: Path, config: LearningConfig, objects: int, seed: int, max_steps: int,
            stop_when, progress: bool) -> Trainer:
    """Train (or resume) the run of this configuration, object count and seed in its own folder."""
    run_dir = work / f"{config.mask}-o{objects}-s{seed}-{config_id(config)}"

    def make_env(settings: TrainSettings) -> SimTrainingEnv:
        return SimTrainingEnv(settings.cell, settings.seed, settings.camera_noise)

    if (run_dir / CHECKPOINT).exists():
        trainer = Trainer.resume(run_dir, make_env, steps=max_steps)
    else:
        settings = TrainSettings(scenario=f"random-{objects}", steps=max_steps, seed=seed)
        trainer = Trainer.new(run_dir, make_env, settings, config)
    if trainer.state.step < max_steps and not stop_when(trainer):
        trainer.run(progress=progress, stop_when=stop_when)
    return trainer


def success_between(state: TrainState, first: int, last: int) -> float | None:
    """Grasp success over the grasp attempts made at steps first..last-1 (None: no attempt there)."""
    outcomes = [ok for step, ok in zip(state.grasp_steps, state.grasp_successes, strict=True)
                if first <= step < last]
    return float(np.mean(outcomes)) if outcomes else None


def record(results_dir: Path, preset_name: str, config: LearningConfig, objects: int, seed: int,
           max_steps: int, trained: TrainState, untrained: TrainState, commit: str | None) -> dict:
    with file_lock(results_dir / "learning_speed.json"):
        return _record_locked(results_dir, preset_name, config, objects, seed, max_steps, trained, untrained,
                              commit)


def _record_locked(results_dir: Path, preset_name: str, config: LearningConfig, objects: int, seed: int,
                   max_steps: int, trained: TrainState, untrained: TrainState, commit: str | None) -> dict:
    results_path = results_dir / "learning_speed.json"
    entries = _load(results_path, [])
    key = {"mask": config.mask, "objects": objects, "max_steps": max_steps, "config": config.to_dict()}
    entry = next((e for e in entries if all(e.get(k) == v for k, v in key.items())), None)
    if entry is None:
        entry = {**key, "preset": preset_name, "seeds": [], "steps_to_80": [], "untrained_grasp_success": [],
                 "untrained_grasp_attempts": [], "success_0_500": [], "success_500_1000": [],
                 "steps_run": [], "commits": [], "machine": provenance()}
        entries.append(entry)
    values = {
        "steps_to_80": steps_to_threshold(trained.grasp_steps, trained.grasp_successes),
        "untrained_grasp_success": float(np.mean(untrained.grasp_successes)),
        "untrained_grasp_attempts": len(untrained.grasp_successes),
        "success_0_500": success_between(trained, 0, 500),
        "success_500_1000": success_between(trained, 500, 1000),
        "steps_run": trained.step,
        "commits": commit,
    }
    if seed in entry["seeds"]:
        index = entry["seeds"].index(seed)
        for name, value in values.items():
            entry[name][index] = value
    else:
        entry["seeds"].append(seed)
        for name, value in values.items():
            entry[name].append(value)
    reached = [s for s in entry["steps_to_80"] if s is not None]
    entry["median_steps_to_80"] = median_steps(entry["steps_to_80"])
    entry["reached"] = f"{len(reached)}/{len(entry['steps_to_80'])}"
    entry["median_untrained_grasp_success"] = float(np.median(entry["untrained_grasp_success"]))
    entry["prior"] = entry["median_untrained_grasp_success"] >= PRIOR_LEVEL
    write_json_atomic(results_path, entries)

    curves_path = results_dir / "learning_speed_curves.json"
    curves = _load(curves_path, {})
    for learning, state in (("trained", trained), ("untrained", untrained)):
        curves[f"{preset_name}|{config_id(config)}|{config.mask}|{objects}|{seed}|{learning}"] = {
            "grasp_steps": state.grasp_steps, "successes": [int(s) for s in state.grasp_successes],
            "steps": state.step}
    write_json_atomic(curves_path, curves)
    draw_curves(results_dir / "learning_speed.png", curves, entries)
    return entry


def median_steps(steps: list[int | None]) -> float | None:
    """The median with a seed that never reached 80 % counted as slower than any (None if the median
    is such a seed)."""
    median = float(np.median([math.inf if s is None else s for s in steps]))
    return None if math.isinf(median) else median


OFF = ", learning off"


def draw_curves(path: Path, curves: dict[str, dict], entries: list[dict]) -> None:
    """One panel per mask and object count, one colour per configuration, named as in the table;
    learning off dashed in its configuration's colour."""
    names = {_raw_config_id(e["config"]): configuration_name(e) for e in entries}
    groups: dict[tuple[str, str], list] = {}
    for name, curve in sorted(curves.items()):
        preset_name, cid, mask, objects, _seed, learning = name.split("|")
        label = names.get(cid, f"{preset_name} {cid}") + (OFF if learning == "untrained" else "")
        groups.setdefault((label, f"{mask} mask, {objects} objects"), []).append(
            (curve["grasp_steps"], curve["successes"]))
    trained = sorted({label for label, _ in groups if not label.endswith(OFF)})
    colour = {label: f"C{i % 10}" for i, label in enumerate(trained)}
    styles = {label: {"linestyle": "--", "color": colour.get(label.removesuffix(OFF), "grey")}
              for label, _ in groups if label.endswith(OFF)}
    styles.update({label: {"color": colour[label]} for label in trained})
    save_curves_by_group(path, groups, "grasp success while training, a line per seed; "
                         "dashed: the same configuration, learning off", styles=styles)


def parse_overrides(pairs: list[str]) -> dict:
    """key=value pairs typed by LearningConfig's own defaults (bool, int, float or str)."""
    defaults = LearningConfig()
    overrides = {}
    for pair in pairs:
        name, _, text = pair.partition("=")
        if not hasattr(defaults, name) or not text:
            raise SystemExit(f"--set {pair!r}: expected KEY=VALUE with KEY one of "
                             f"{[f.name for f in dataclasses.fields(LearningConfig)]}")
        kind = type(getattr(defaults, name))
        if kind is bool:
            if text.lower() not in ("true", "false"):
                raise SystemExit(f"--set {pair!r}: expected true or false")
            overrides[name] = text.lower() == "true"
        else:
            overrides[name] = kind(text)
    return overrides


def median_known(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f} %"


def configuration_name(entry: dict) -> str:
    """The preset, and each setting the entry's config changes from it (e.g. `twin + augment=False`)."""
    base = PRESETS[entry["preset"]].to_dict()
    config = {**LearningConfig().to_dict(), **entry["config"]}  # a setting added since: its default then
    changed = [f"{k}={v}" for k, v in config.items() if k != "mask" and base.get(k) != v]
    return " + ".join([entry["preset"], *changed])


def markdown_table(entries: list[dict]) -> str:
    """The results as the Markdown table the README and docs/learning.md show."""
    lines = ["| preset, mask, objects | seeds | steps to 80 % per seed (max) | median | grasp success, "
             "steps 0-500 / 500-1000 (median) | learning off: grasp success (median) |",
             "|---|---|---|---|---|---|"]
    for e in entries:
        order = sorted(range(len(e["seeds"])), key=e["seeds"].__getitem__)
        per_seed = " / ".join("-" if e["steps_to_80"][i] is None else str(e["steps_to_80"][i]) for i in order)
        median = "not reached" if e["median_steps_to_80"] is None else f"{e['median_steps_to_80']:.0f}"
        early, late = (percent(median_known(e[k])) for k in ("success_0_500", "success_500_1000"))
        prior = ", a prior" if e["prior"] else ""
        seeds = ", ".join(str(e["seeds"][i]) for i in order)
        lines.append(f"| {configuration_name(e)}, {e['mask']}, {e['objects']} | {seeds} | "
                     f"{per_seed} ({e['max_steps']}) | {median} | {early} / {late} | "
                     f"{percent(e['median_untrained_grasp_success'])}{prior} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="twin")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one learning setting of the preset (repeatable)")
    parser.add_argument("--masks", default="none,binary,centre")
    parser.add_argument("--objects", default="10", help="comma-separated counts")
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    parser.add_argument("--max-steps", type=int, default=2500)
    parser.add_argument("--min-steps", type=int, default=1000,
                        help="train at least this long, so the 500-1000 window is measured")
    parser.add_argument("--untrained-grasps", type=int, default=100,
                        help="grasp attempts of the learning-off run")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each run")
    parser.add_argument("--workers", type=int, help="runs at once (default: as many as fit the cores; "
                        "1: one after another in this process, no Ray)")
    parser.add_argument("--ray-address", help="run on this Ray cluster (`ray start --head` prints it)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/twin-bench-learning"))
    parser.add_argument("--results", type=Path, default=RESULTS_DIR)
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--table", action="store_true",
                        help="print the results file as a Markdown table; run nothing")
    parser.add_argument("--plot", action="store_true",
                        help="draw learning_speed.png again from the results files; run nothing")
    args = parser.parse_args()
    if args.table or args.plot:
        entries = _load(args.results / "learning_speed.json", [])
        if args.plot:
            curves = _load(args.results / "learning_speed_curves.json", {})
            draw_curves(args.results / "learning_speed.png", curves, entries)
        if args.table:
            print(markdown_table(entries))
        return 0
    torch.set_num_threads(args.threads)
    settings = SweepSettings(
        preset=args.preset, overrides=tuple(parse_overrides(args.set).items()),
        masks=tuple(m.strip() for m in args.masks.split(",")),
        objects=tuple(int(v) for v in args.objects.split(",")),
        seeds=tuple(int(v) for v in args.seeds.split(",")),
        max_steps=args.max_steps, min_steps=args.min_steps, untrained_grasps=args.untrained_grasps,
        work=args.work, results=args.results, progress=not args.quiet)
    try:
        ray = RaySettings(workers=args.workers, address=args.ray_address, threads_per_run=args.threads)
        sweep(settings, ray)
    except TwinError as error:  # Ray asked for but not installed, a bad setting: one line
        print(f"bench_learning_speed: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
