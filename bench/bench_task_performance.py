"""Task performance (the paper's Tables 1 and 2): completion, grasp success and action efficiency of
trained checkpoints on the six scenarios and the packed arrangements, with VPG's definitions
(twin.metrics), greedy (epsilon 0), no learning during the trials.

    .venv/bin/python bench/bench_task_performance.py                       # the shipped model
    .venv/bin/python bench/bench_task_performance.py --checkpoint none=RUN1 --checkpoint binary=RUN2 \
        --trials 20 --scenarios static-easy,static-medium,static-hard,dynamic-easy,dynamic-medium,\
dynamic-hard,packed

Each (label, scenario) result is saved to bench/results/task_performance.json as soon as it is done
and skipped when already there, so the table fills over several sittings. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from benchlib import file_lock, provenance, source_commit  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.learning.agent import DEFAULT_MODEL, load_policy  # noqa: E402
from twin.learning.evaluation import evaluate  # noqa: E402
from twin.learning.simenv import SimTrainingEnv  # noqa: E402
from twin.scenarios import SCENARIOS  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "task_performance.json"
SIX = "static-easy,static-medium,static-hard,dynamic-easy,dynamic-medium,dynamic-hard"


def scenario_names(spec: str) -> list[str]:
    names = []
    for name in (s.strip() for s in spec.split(",") if s.strip()):
        names += sorted(n for n in SCENARIOS if n.startswith("packed-")) if name == "packed" else [name]
    return names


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
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    checkpoints = dict(spec.split("=", 1) for spec in args.checkpoint) if args.checkpoint \
        else {"shipped": str(DEFAULT_MODEL)}
    results = json.loads(args.out.read_text()) if args.out.exists() else \
        {"bench": "task_performance", "machine": provenance(), "results": []}
    env = SimTrainingEnv(seed=args.seed)
    commit = source_commit()  # the twin's behaviour is part of what is measured
    for label, path in checkpoints.items():
        checkpoint = Path(path) / "checkpoint.pt" if Path(path).is_dir() else Path(path)
        policy = load_policy(checkpoint, seed=args.seed)
        for name in scenario_names(args.scenarios):
            done = any(r["label"] == label and r["scenario"] == name and r["trials"] >= args.trials
                       and r["seed"] == args.seed for r in results["results"])
            if done:
                print(f"{label} {name}: already in the results")
                continue
            started = time.perf_counter()
            result = evaluate(env, policy, name, args.trials, args.seed, None)
            options = {"epsilon": policy.epsilon, "avoid_repeats": policy.avoid_repeats,
                       "max_pushes": policy.max_pushes, "keep_in": policy.keep_in}
            row = {"label": label, "checkpoint": str(checkpoint), "mask": policy.config.mask,
                   "policy_options": options, "commit": commit,
                   "seed": args.seed, **summary_of(result), "wall_s": round(time.perf_counter() - started, 1)}
            with file_lock(args.out):  # other processes may have added rows meanwhile
                results = json.loads(args.out.read_text()) if args.out.exists() else results
                results["results"] = [r for r in results["results"]
                                      if not (r["label"] == label and r["scenario"] == name)] + [row]
                write_json_atomic(args.out, results)
            s = result.summary
            print(f"{label} {name}: completion {s.completion:.1%}, grasp success {s.grasp_success:.1%}, "
                  f"action efficiency {s.action_efficiency:.1%} ({s.trials} trials)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
