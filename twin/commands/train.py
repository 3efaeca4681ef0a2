"""`twin train`: Q-learning on the simulated cell, checkpointed every step, exactly resumable."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from twin.argtypes import COUNT, FINITE, PROBABILITY, SEED, THREADS, integer
from twin.errors import ConfigError

MASKS = ("none", "binary", "centre", "centre-on-object")  # twin.learning.config.MASKS, without torch
LEARNING_FLAGS = ("backbone", "optimiser", "lr", "epsilon", "epsilon_decay", "replay", "replay_batch",
                  "replay_updates", "replay_rule", "augment", "border", "recompute_replay_labels",
                  "clear_jaws", "lost_object_fails", "keep_in", "bound_target", "learn_while_acting",
                  "avoid_repeats", "max_pushes", "precision")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("train", help="train the push/grasp Q-policy in simulation")
    parser.add_argument("--mask", default="centre", choices=MASKS)
    parser.add_argument("--objects", type=integer(1, 16), default=10,
                        help="objects per scene (scenario random-N)")
    parser.add_argument("--scenario", help="train on this scenario (a name or a twin-arrangement/1 JSON "
                        "file) instead of random-N")
    parser.add_argument("--steps", type=COUNT, help="steps (default 1000; --resume: the run's)")
    parser.add_argument("--seed", type=SEED, default=0)
    parser.add_argument("--out", metavar="RUN_DIR", help="run folder for checkpoints, log and curve")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in this folder exactly")
    parser.add_argument("--cell", help="cell config TOML (default: the shipped one)")
    parser.add_argument("--preset", default="twin", choices=("twin", "paper"),
                        help="learning settings to start from: twin (the best measured here, default) or "
                        "paper (VPG's: SGD 1e-4, one replay sample); the flags below override it")
    learning = parser.add_argument_group("learning settings (default: the preset's)")
    learning.add_argument("--backbone", choices=("fast", "densenet121"))
    learning.add_argument("--optimiser", choices=("sgd", "adam"))
    learning.add_argument("--lr", type=FINITE)
    learning.add_argument("--epsilon", type=PROBABILITY, help="probability of a random primitive")
    learning.add_argument("--epsilon-decay", type=PROBABILITY, help="per step (VPG's code: 0.9998)")
    learning.add_argument("--replay", action=argparse.BooleanOptionalAction, help="prioritised replay")
    learning.add_argument("--replay-batch", type=integer(), help="replayed samples per update (VPG: 1)")
    learning.add_argument("--replay-updates", type=integer(),
                          help="replayed updates per executed action (VPG: 1)")
    learning.add_argument("--replay-rule", choices=("vpg", "balanced"),
                          help="vpg: same primitive, opposite outcome; balanced: every primitive and outcome")
    learning.add_argument("--augment", action=argparse.BooleanOptionalAction,
                          help="replayed samples under random symmetries of the square (not in the paper)")
    learning.add_argument("--border", choices=("zeros", "table", "extended"),
                          help="what the network sees past the map: zeros (VPG), the table's colour, or "
                          "that with its convolutions padded by the edge (extended)")
    learning.add_argument("--recompute-replay-labels", action=argparse.BooleanOptionalAction,
                          help="relabel replayed samples with the current network (not in the paper)")
    learning.add_argument("--clear-jaws", action=argparse.BooleanOptionalAction,
                          help="grasp only where the open jaws land on nothing (a prior, not in the paper)")
    learning.add_argument("--lost-object-fails", action=argparse.BooleanOptionalAction,
                          help="no reward for an action after which an object left the workspace (not VPG)")
    learning.add_argument("--keep-in", action=argparse.BooleanOptionalAction,
                          help="no push whose reach leaves the workspace, in training too (not in the paper)")
    learning.add_argument("--bound-target", action=argparse.BooleanOptionalAction,
                          help="clip max Q(s') in the label to [0, 1 / (1 - gamma)] (not in the paper)")
    learning.add_argument("--learn-while-acting", action=argparse.BooleanOptionalAction,
                          help="learn from every action while the next one runs, as VPG's loop does")
    learning.add_argument("--avoid-repeats", action=argparse.BooleanOptionalAction,
                          help="never retry a failed action on an unchanged scene (not in the paper)")
    learning.add_argument("--max-pushes", type=integer(0),
                          help="after this many pushes in a row the next action is a grasp (0: no limit)")
    learning.add_argument("--precision", choices=("auto", "fp32", "bf16"))
    parser.add_argument("--threads", type=THREADS, default=1, help="torch CPU threads (of the learner and "
                        "of each cell)")
    cells = parser.add_argument_group("several simulated cells feeding one learner (Ray, "
                                      "docs/distributed.md)")
    cells.add_argument("--actors", type=COUNT, help="simulated cells acting at once, as Ray actors "
                       "(default 1: the single loop; --resume: the run's)")
    cells.add_argument("--broadcast-every", type=COUNT, default=1,
                       help="learner updates between the weights sent to the cells (default 1)")
    cells.add_argument("--ray-address", help="run the cells on this Ray cluster (default: a local Ray)")
    parser.add_argument("--no-camera-noise", action="store_true", help="render depth without D415 noise")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--record", metavar="RUN.rrd", help="record every step to a Rerun file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from twin.learning.config import preset
    from twin.learning.simenv import SimTrainingEnv
    from twin.learning.trainer import Trainer, TrainSettings

    torch.set_num_threads(args.threads)

    def make_env(settings: TrainSettings) -> SimTrainingEnv:
        return SimTrainingEnv(settings.cell, settings.seed, settings.camera_noise)

    from twin.distributed import RaySettings, import_ray
    from twin.learning.parallel import ActorSettings, ParallelTrainer, is_parallel_run

    ray = RaySettings(address=args.ray_address, threads_per_run=args.threads)
    parallel = is_parallel_run(Path(args.resume)) if args.resume else (args.actors or 1) > 1
    if args.ray_address and not parallel:
        raise ConfigError("--ray-address runs the cells of --actors N (N > 1) on a cluster")
    if args.record and parallel:
        raise ConfigError("--record records one cell: use it with --actors 1")
    if parallel:
        import_ray()  # before any run folder is made: a one-line error naming the extra without it
    if args.resume and parallel:
        trainer = ParallelTrainer.continue_run(Path(args.resume), ray, steps=args.steps, actors=args.actors)
    elif args.resume:
        if (args.actors or 1) > 1:
            raise ConfigError(f"{args.resume} is a single-cell run: resume it without --actors")
        trainer = Trainer.resume(Path(args.resume), make_env, steps=args.steps)
    else:
        if not args.out:
            raise ConfigError("--out RUN_DIR is required (or --resume RUN_DIR)")
        steps = 1000 if args.steps is None else args.steps
        scenario = args.scenario or f"random-{args.objects}"
        from twin.config import load_cell_config
        from twin.scenarios import get_scenario

        get_scenario(scenario, load_cell_config(args.cell).workspace.bounds)
        given = {name: getattr(args, name) for name in LEARNING_FLAGS if getattr(args, name) is not None}
        config = preset(args.preset, mask=args.mask, **given)
        settings = TrainSettings(scenario=scenario, steps=steps, seed=args.seed, cell=args.cell,
                                 camera_noise=not args.no_camera_noise)
        if parallel:
            actors = ActorSettings(args.actors, args.broadcast_every)
            trainer = ParallelTrainer.start(Path(args.out), settings, config, actors, ray)
        else:
            trainer = Trainer.new(Path(args.out), make_env, settings, config)
    sinks = []
    if args.record:  # in the sinks' own process, as for `twin run`: as a thread here it took the GIL
        from twin.events import EventBus  # from the trainer (+37 % wall per training step)
        from viewer.sink import SinkRequest
        from viewer.sinks import start_sinks

        trainer.bus = EventBus()
        request = SinkRequest(record=args.record, cell=trainer.settings.cell,  # the run's cell
                              properties={"command": "twin train", "seed": trainer.settings.seed,
                                          "run_dir": str(trainer.run_dir)})
        sinks = start_sinks(request, trainer.bus, None, trainer.env.world)
    try:
        summary = trainer.run(progress=not args.quiet)
    finally:
        for sink in sinks:
            sink.close()
    print(json.dumps({"run_dir": str(trainer.run_dir), **summary}))
    return 0
