"""`twin train`: Q-learning on the simulated cell, checkpointed every step, exactly resumable."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from twin.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("train", help="train the push/grasp Q-policy in simulation")
    parser.add_argument("--mask", default="centre", help="none | binary | centre | centre-on-object")
    parser.add_argument("--objects", type=int, default=10, help="objects per scene (scenario random-N)")
    parser.add_argument("--scenario", help="train on this scenario instead of random-N")
    parser.add_argument("--steps", type=int, help="steps (default 1000; --resume: the run's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", metavar="RUN_DIR", help="run folder for checkpoints, log and curve")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in this folder exactly")
    parser.add_argument("--cell", help="cell config TOML (default: the shipped one)")
    parser.add_argument("--backbone", default="fast", help="fast | densenet121")
    parser.add_argument("--optimiser", default="sgd", help="sgd (the paper's) | adam")
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--epsilon", type=float, default=0.5, help="probability of a random primitive")
    parser.add_argument("--epsilon-decay", type=float, default=1.0, help="per step (VPG's code: 0.9998)")
    parser.add_argument("--no-replay", action="store_true", help="no prioritised replay sample")
    parser.add_argument("--replay-batch", type=int, default=1, help="replayed samples per update (VPG: 1)")
    parser.add_argument("--replay-updates", type=int, default=1, help="replayed updates per action (VPG: 1)")
    parser.add_argument("--replay-rule", default="vpg", choices=("vpg", "balanced"),
                        help="vpg: same primitive, opposite outcome; balanced: every primitive and outcome")
    parser.add_argument("--augment", action="store_true",
                        help="replayed samples under random symmetries of the square (not in the paper)")
    parser.add_argument("--border", default="zeros", choices=("zeros", "table"),
                        help="what the network sees past the map: zeros (VPG) or the table's colour")
    parser.add_argument("--recompute-replay-labels", action="store_true",
                        help="relabel replayed samples with the current network (not in the paper)")
    parser.add_argument("--clear-jaws", action="store_true",
                        help="grasp only at rotations whose open jaws land on nothing (not in the paper)")
    parser.add_argument("--lost-object-fails", action="store_true",
                        help="no reward for an action after which an object left the workspace (not VPG)")
    parser.add_argument("--precision", default="auto", help="auto | fp32 | bf16")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--no-camera-noise", action="store_true", help="render depth without D415 noise")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--record", metavar="RUN.rrd", help="record every step to a Rerun file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from twin.learning.config import LearningConfig
    from twin.learning.simenv import SimTrainingEnv
    from twin.learning.trainer import Trainer, TrainSettings

    if args.threads < 1:
        raise ConfigError(f"--threads {args.threads}: expected at least 1")
    torch.set_num_threads(args.threads)

    def make_env(settings: TrainSettings) -> SimTrainingEnv:
        return SimTrainingEnv(settings.cell, settings.seed, settings.camera_noise)

    if args.resume:
        if args.steps is not None and args.steps < 1:
            raise ConfigError(f"--steps {args.steps}: expected a positive number of steps")
        trainer = Trainer.resume(Path(args.resume), make_env, steps=args.steps)
    else:
        if not args.out:
            raise ConfigError("--out RUN_DIR is required (or --resume RUN_DIR)")
        steps = 1000 if args.steps is None else args.steps
        if steps < 1:
            raise ConfigError(f"--steps {steps}: expected a positive number of steps")
        if not 1 <= args.objects <= 16:
            raise ConfigError(f"--objects {args.objects}: expected 1..16")
        scenario = args.scenario or f"random-{args.objects}"
        from twin.scenarios import get_scenario

        get_scenario(scenario)
        config = LearningConfig(
            backbone=args.backbone, mask=args.mask, optimiser=args.optimiser, lr=args.lr,
            epsilon=args.epsilon, epsilon_decay=args.epsilon_decay, replay=not args.no_replay,
            recompute_replay_labels=args.recompute_replay_labels, replay_batch=args.replay_batch,
            replay_updates=args.replay_updates, replay_rule=args.replay_rule, augment=args.augment,
            border=args.border, clear_jaws=args.clear_jaws,
            lost_object_fails=args.lost_object_fails, precision=args.precision)
        settings = TrainSettings(scenario=scenario, steps=steps, seed=args.seed, cell=args.cell,
                                 camera_noise=not args.no_camera_noise)
        trainer = Trainer.new(Path(args.out), make_env, settings, config)
    sinks = []
    if args.record:  # in the sinks' own process, as for `twin run`: as a thread here it took the GIL
        from twin.events import EventBus  # from the trainer (+37 % wall per training step)
        from viewer.placement import off_sinks_cpus
        from viewer.sinks import start_sinks

        trainer.bus = EventBus()
        request = argparse.Namespace(record=args.record, cell=trainer.settings.cell)  # the run's cell
        sinks = start_sinks(request, trainer.bus, None, trainer.env.world,
                            properties={"command": "twin train", "seed": trainer.settings.seed,
                                        "run_dir": str(trainer.run_dir)})
        if sinks:
            trainer.while_stepping = off_sinks_cpus
    try:
        summary = trainer.run(progress=not args.quiet)
    finally:
        for sink in sinks:
            sink.close()
    print(json.dumps({"run_dir": str(trainer.run_dir), **summary}))
    return 0
