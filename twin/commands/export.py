"""`twin export`: a training run folder as a dataset other tools read (LeRobot's layout, Parquet)."""

from __future__ import annotations

import argparse

FORMATS = ["parquet"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export", help="write a training run as a dataset (LeRobot layout, one Parquet row per action)")
    parser.add_argument("run_dir", metavar="RUN_DIR",
                        help="the --out of `twin train` (or of `twin run --mode real --train`)")
    parser.add_argument("--format", choices=FORMATS, default="parquet",
                        help="parquet: LeRobot v2.1 (meta/info.json, data/chunk-*/episode_*.parquet)")
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="the dataset folder to create (must not exist)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from twin.datasets.lerobot import LeRobotSettings, write_lerobot
    from twin.datasets.run_folder import read_run_folder

    out = write_lerobot(read_run_folder(Path(args.run_dir)), LeRobotSettings(out=Path(args.out)))
    print(f"{out}: {sum(1 for _ in out.glob('data/chunk-*/episode_*.parquet'))} episodes")
    return 0
