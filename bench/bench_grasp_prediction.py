"""Which learning settings make the grasp network learn from few grasps: an offline ablation.

A finished training run's grasp attempts (heightmaps, pixel, rotation, outcome) are replayed in their
order through the learner of each configuration: the first --train grasps are learned from one at
a time, exactly as `twin train` would (the executed sample, then the configuration's replay), with
the label the grasp's reward (its future term left out: the same for every configuration). The
network is then scored on grasps it never saw (attempts --test-from onwards, later episodes): the
ROC AUC of its Q at the executed pixel and rotation against the outcome (0.5 = no better than
chance), and the success rate of the test grasps it ranks in its top quarter. The exploration
settings (epsilon, avoid_repeats) do not act here; the online runs measure those.

    .venv/bin/python bench/bench_grasp_prediction.py --run runs/bench-learning/centre-o10-s0-XXXX

Results: bench/results/grasp_prediction.json (per configuration: the seeds' AUCs, their median,
top-quarter success). Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from benchlib import RESULTS_DIR, provenance, source_commit, write_result  # noqa: E402

from twin.datasets.run_folder import ActionRecord, read_run_folder  # noqa: E402
from twin.learning.agent import LearnedPolicy, heightmaps_to_tensors  # noqa: E402
from twin.learning.config import PRESETS, LearningConfig  # noqa: E402
from twin.learning.learner import Learner  # noqa: E402
from twin.learning.replay import Transition  # noqa: E402

TWIN = PRESETS["twin"]
VARIANTS: dict[str, LearningConfig] = {
    "twin": TWIN,
    "twin, no symmetries": dataclasses.replace(TWIN, augment=False),
    "twin, VPG's replay (one sample, same primitive, opposite outcome)": dataclasses.replace(
        TWIN, replay_batch=1, replay_rule="vpg"),
    "twin, zero border": dataclasses.replace(TWIN, border="zeros"),
    "twin, SGD 1e-4 (the paper's optimiser)": dataclasses.replace(TWIN, optimiser="sgd", lr=1e-4),
    "paper": PRESETS["paper"],
    "twin, 4 replayed updates per action": dataclasses.replace(TWIN, replay_updates=4),
    "twin, 16 replayed samples per update": dataclasses.replace(TWIN, replay_batch=16),
    "twin, Adam 3e-3": dataclasses.replace(TWIN, lr=3e-3),
    "twin, Adam 3e-4": dataclasses.replace(TWIN, lr=3e-4),
}


def roc_auc(scores: np.ndarray, outcomes: np.ndarray) -> float:
    """P(score of a success > score of a failure), ties counting half (the Mann-Whitney statistic)."""
    wins = scores[outcomes][:, None] - scores[~outcomes][None, :]
    return float(np.mean((wins > 0) + 0.5 * (wins == 0)))


def learn_and_score(run, config: LearningConfig, train: list[ActionRecord], test: list[ActionRecord],
                    seed: int) -> dict:
    torch.manual_seed(seed)
    policy = LearnedPolicy(config.make_network(), config, np.random.default_rng(seed))
    learner = Learner(policy, run.store)
    for index, action in enumerate(train):
        transition = Transition(step=index, kind="grasp", pixel=action.pixel, rotation=action.rotation,
                                reward=action.reward, success=action.success, terminal=True,
                                state_id=action.state_id, next_id=action.next_id, predicted=0.0,
                                label=action.reward)
        learner.learn(transition)
    policy.net.eval()
    scores = []
    with torch.no_grad():
        for action in test:
            color, depth = heightmaps_to_tensors(run.heightmaps(action.state_id), policy.device)
            q = policy.net.nets["grasp"].forward_rows(color, depth, [action.rotation])[0]
            scores.append(float(q[action.pixel]))
    scores_array, outcomes = np.asarray(scores), np.asarray([a.success for a in test])
    top = scores_array >= np.quantile(scores_array, 0.75)
    return {"auc": roc_auc(scores_array, outcomes), "top_quarter_success": float(outcomes[top].mean())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a finished `twin train` run folder")
    parser.add_argument("--train", type=int, default=150, help="grasp attempts learned from")
    parser.add_argument("--test-from", type=int, default=250, help="first held-out grasp attempt")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--variants", help="comma-separated variant names (default: all)")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "grasp_prediction.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = read_run_folder(args.run)
    grasps = [a for a in run.actions if a.kind == "grasp" and not a.refused]
    train, test = grasps[:args.train], grasps[args.test_from:]
    if len(train) < args.train or len(test) < 50:
        raise SystemExit(f"{args.run}: {len(grasps)} grasp attempts; expected at least {args.test_from + 50}")
    names = args.variants.split(",") if args.variants else list(VARIANTS)
    seeds = [int(s) for s in args.seeds.split(",")]
    results = {}
    for name in names:
        started = time.perf_counter()
        runs = [learn_and_score(run, VARIANTS[name], train, test, seed) for seed in seeds]
        aucs, tops = [r["auc"] for r in runs], [r["top_quarter_success"] for r in runs]
        results[name] = {"config": VARIANTS[name].to_dict(), "auc": aucs,
                         "median_auc": float(np.median(aucs)),
                         "top_quarter_success": tops, "wall_s": round(time.perf_counter() - started, 1)}
        print(f"{name}: AUC {' / '.join(f'{a:.3f}' for a in aucs)} (median {np.median(aucs):.3f}); "
              f"top-quarter success {' / '.join(f'{t:.0%}' for t in tops)}", flush=True)
    write_result(args.out, {"run": str(args.run), "train_grasps": len(train), "test_grasps": len(test),
                            "test_success_rate": float(np.mean([a.success for a in test])), "seeds": seeds,
                            "variants": results, "commit": source_commit(), "provenance": provenance()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
