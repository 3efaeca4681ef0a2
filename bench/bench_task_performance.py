"""Task performance (the paper's Tables 1 and 2): completion, grasp success and action efficiency of
trained checkpoints on the six scenarios and the packed arrangements, with VPG's definitions
(twin.metrics), greedy (epsilon 0), no learning during the trials.

    .venv/bin/python bench/bench_task_performance.py                       # the shipped model
    .venv/bin/python bench/bench_task_performance.py --checkpoint none=RUN1 --checkpoint binary=RUN2 \
        --trials 20 --scenarios static-easy,static-medium,static-hard,dynamic-easy,dynamic-medium,\
dynamic-hard,packed

Each (label, scenario) result is saved to bench/results/task_performance.json as soon as it is done
and skipped when already there, so the table fills over several sittings. The (label, scenario)
evaluations are independent: by default Ray tasks on a local Ray with as many workers as fit the
cores, on a cluster with `--ray-address ADDR`, one after another here with `--workers 1` (or without
Ray); each builds its own policy and cell, so the figures are the same either way, and this process
alone writes the results file, as they finish. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from benchlib import file_lock, provenance, source_commit  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.distributed import RaySettings, run_all  # noqa: E402
from twin.errors import TwinError  # noqa: E402
from twin.learning.agent import DEFAULT_MODEL, load_policy  # noqa: E402
from twin.learning.evaluation import EvalJob, ScenarioResult, evaluate_job  # noqa: E402
from twin.scenarios import SCENARIOS  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "task_performance.json"
SIX = "static-easy,static-medium,static-hard,dynamic-easy,dynamic-medium,dynamic-hard"


def scenario_names(spec: str) -> list[str]:
    names = []
    for name in (s.strip() for s in spec.split(",") if s.strip()):
        names += sorted(n for n in SCENARIOS if n.startswith("packed-")) if name == "packed" else [name]
    return names


def evaluate_labelled(job: tuple[str, EvalJob]) -> ScenarioResult:
    """One (label, scenario) evaluation, as a Ray task or here."""
    return evaluate_job(job[1])


def summary_of(result) -> dict:
    """The evaluation's figures without its per-trial rows: the results file keeps summaries."""
    return {key: value for key, value in result.as_dict().items() if key != "per_trial"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", metavar="LABEL=PATH",
                        help="a checkpoint to evaluate (default: shipped=the shipped model)")
    parser.add_argument("--scenarios", default=SIX + ",packed")
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each evaluation")
    parser.add_argument("--workers", type=int, help="evaluations at once (default: as many as fit the "
                        "cores; 1: one after another in this process, no Ray)")
    parser.add_argument("--ray-address", help="run on this Ray cluster (`ray start --head` prints it)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    checkpoints = dict(spec.split("=", 1) for spec in args.checkpoint) if args.checkpoint \
        else {"shipped": str(DEFAULT_MODEL)}
    results = json.loads(args.out.read_text()) if args.out.exists() else \
        {"bench": "task_performance", "machine": provenance(), "results": []}
    commit = source_commit()  # the twin's behaviour is part of what is measured
    jobs: list[tuple[str, EvalJob]] = []
    policies = {}
    for label, path in checkpoints.items():
        checkpoint = (Path(path) / "checkpoint.pt" if Path(path).is_dir() else Path(path)).resolve()
        policies[label] = load_policy(checkpoint, seed=args.seed)  # the options each job's policy has
        for name in scenario_names(args.scenarios):
            done = any(r["label"] == label and r["scenario"] == name and r["trials"] >= args.trials
                       and r["seed"] == args.seed for r in results["results"])
            if done:
                print(f"{label} {name}: already in the results")
                continue
            jobs.append((label, EvalJob(name, args.trials, args.seed, checkpoint)))

    def on_done(job: tuple[str, EvalJob], result: ScenarioResult) -> None:
        label, spec = job
        policy = policies[label]
        options = {"epsilon": policy.epsilon, "avoid_repeats": policy.avoid_repeats,
                   "max_pushes": policy.max_pushes, "keep_in": policy.keep_in}
        row = {"label": label, "checkpoint": str(spec.checkpoint), "mask": policy.config.mask,
               "policy_options": options, "commit": commit,
               "seed": args.seed, **summary_of(result), "wall_s": round(result.wall_s, 1)}
        with file_lock(args.out):  # other processes may have added rows meanwhile
            results = json.loads(args.out.read_text()) if args.out.exists() else \
                {"bench": "task_performance", "machine": provenance(), "results": []}
            results["results"] = [r for r in results["results"]
                                  if not (r["label"] == label and r["scenario"] == spec.scenario)] + [row]
            write_json_atomic(args.out, results)
        s = result.summary
        print(f"{label} {spec.scenario}: completion {s.completion:.1%}, grasp success {s.grasp_success:.1%}, "
              f"action efficiency {s.action_efficiency:.1%} ({s.trials} trials)", flush=True)

    try:
        ray = RaySettings(workers=args.workers, address=args.ray_address, threads_per_run=args.threads)
        run_all(evaluate_labelled, jobs, ray, on_done)
    except TwinError as error:  # Ray asked for but not installed, a bad setting: one line
        print(f"bench_task_performance: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
