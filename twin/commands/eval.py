"""`twin eval`: test trials of a trained checkpoint; completion, grasp success, action efficiency."""

from __future__ import annotations

import argparse
import json

from twin.argtypes import COUNT, PROBABILITY, SEED, THREADS
from twin.commands.train import MASKS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="evaluate a trained policy on scenarios in simulation")
    parser.add_argument("--checkpoint", help="checkpoint.pt or run folder (default: the shipped model)")
    parser.add_argument("--scenario", default="static-hard",
                        help="a name (see `twin scenarios`) or a twin-arrangement/1 JSON file; several: a,b")
    parser.add_argument("--trials", type=COUNT, default=20)
    parser.add_argument("--seed", type=SEED, default=0)
    parser.add_argument("--mask", choices=MASKS, help="override the checkpoint's mask")
    parser.add_argument("--epsilon", type=PROBABILITY, default=0.0, help="exploration during evaluation")
    parser.add_argument("--learn", action="store_true", help="keep learning during the trials (in memory)")
    parser.add_argument("--max-actions", type=COUNT, default=None,
                        help="end a trial after this many actions (default 3 x objects + 10)")
    parser.add_argument("--cell", help="cell config TOML (default: the shipped one)")
    parser.add_argument("--threads", type=THREADS, default=1,
                        help="torch CPU threads (of each scenario's run)")
    parser.add_argument("--workers", type=THREADS, help="scenarios evaluated at once, as Ray tasks "
                        "(default: as many as fit the cores; 1: one after another here, no Ray)")
    parser.add_argument("--ray-address", help="evaluate on this Ray cluster (docs/distributed.md)")
    parser.add_argument("--no-camera-noise", action="store_true")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON line, last")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import torch

    from twin.config import load_cell_config
    from twin.distributed import RaySettings, parallel_workers, run_all
    from twin.learning.agent import load_policy
    from twin.learning.evaluation import EvalJob, ScenarioResult, evaluate, evaluate_job
    from twin.learning.learner import Learner
    from twin.learning.observations import ObservationStore
    from twin.learning.simenv import SimTrainingEnv
    from twin.scenarios import get_scenario

    names = [name.strip() for name in args.scenario.split(",") if name.strip()]
    workspace = load_cell_config(args.cell).workspace.bounds
    scenarios = [get_scenario(name, workspace) for name in names]
    torch.set_num_threads(args.threads)
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    if checkpoint is not None and checkpoint.is_dir():
        checkpoint = checkpoint / "checkpoint.pt"
    policy = load_policy(checkpoint, mask=args.mask, epsilon=args.epsilon, seed=args.seed)
    results: dict[str, ScenarioResult] = {}

    def report(result: ScenarioResult) -> None:
        results[result.scenario] = result
        s = result.summary
        print(f"{result.scenario}: completion {s.completion:.1%}, grasp success {s.grasp_success:.1%} "
              f"(sd {s.grasp_success_std:.1%}), action efficiency {s.action_efficiency:.1%} "
              f"(sd {s.action_efficiency_std:.1%}), {s.trials} trials, {result.wall_s:.0f} s", flush=True)

    if args.learn:  # learning carries over from one scenario to the next: one policy, in order, here
        env = SimTrainingEnv(args.cell, args.seed, camera_noise=not args.no_camera_noise)
        learner = Learner(policy, ObservationStore(None, env.config.workspace.bounds))
        for scenario in scenarios:
            report(evaluate(env, policy, scenario.name, args.trials, args.seed, args.max_actions,
                            progress=not args.json, learner=learner))
    else:  # each scenario from a fresh policy and cell: the same figures serially or as Ray tasks
        ray = RaySettings(workers=args.workers, address=args.ray_address,
                          threads_per_run=max(1, args.threads))
        serial = parallel_workers(ray, len(scenarios)) == 1
        # absolute paths: a Ray worker need not share this process's working directory
        where = checkpoint.resolve() if checkpoint is not None else None
        cell = str(Path(args.cell).resolve()) if args.cell else None
        jobs = [EvalJob(scenario.name, args.trials, args.seed, where, args.mask, args.epsilon,
                        args.max_actions, cell, not args.no_camera_noise, progress=serial and not args.json)
                for scenario in scenarios]
        run_all(evaluate_job, jobs, ray, lambda _job, result: report(result))
    ordered = [results[scenario.name] for scenario in scenarios]
    if args.json:
        print(json.dumps({"checkpoint": str(checkpoint or "shipped"), "mask": policy.config.mask,
                          "seed": args.seed, "results": [r.as_dict() for r in ordered]}))
    return 0
