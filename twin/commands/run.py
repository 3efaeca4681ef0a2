"""`twin run`: the policy acting on the simulated cell or on the real one; only --mode differs."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run a policy on the simulated or the real cell")
    parser.add_argument("--mode", choices=["sim", "real"], default="sim")
    parser.add_argument("--cell", help="cell config TOML (default: the shipped twin/data/cell.toml)")
    parser.add_argument("--policy", default="learned", help="heuristic | learned")
    parser.add_argument("--checkpoint", help="policy checkpoint (default: the shipped model)")
    parser.add_argument("--scenario", default="static-medium",
                        help="a name (see `twin scenarios`) or a twin-arrangement/1 JSON file")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON line, last")

    viewing = parser.add_argument_group("viewers (viewer package)")
    viewing.add_argument("--viewer", choices=["none", "viser", "rerun"], default="none")
    viewing.add_argument("--viewer-host", default="127.0.0.1",
                         help="address to listen on (default 127.0.0.1; others need --viewer-allow-remote)")
    viewing.add_argument("--viewer-allow-remote", action="store_true",
                         help="let --viewer-host bind beyond loopback (anyone on the network can watch)")
    viewing.add_argument("--viewer-control", action="store_true",
                         help="the page's Pause / Resume / Single step / Stop act (only from the printed "
                         "URL, which carries a random token for this run)")
    viewing.add_argument("--viewer-port", type=int, default=8080)
    viewing.add_argument("--viewer-optional", action="store_true",
                         help="warn and keep running when the viewer cannot start")
    viewing.add_argument("--record", metavar="RUN.rrd", help="record a Rerun stream to this file")

    real = parser.add_argument_group("real mode")
    real.add_argument("--robot", metavar="HOST", help="HRSS controller address")
    real.add_argument("--robot-ports", default="1503,1504,1505", metavar="CMD,EVENT,FILE",
                      help="the controller's command, event and file ports")
    real.add_argument("--camera", default="realsense",
                      help="realsense[:SERIAL] | bag:FILE | emulator[:PORT] (on the robot's host)")
    real.add_argument("--calibration", metavar="FILE", help="camera-to-base calibration file")
    real.add_argument("--train", action="store_true", help="keep training online on the real cell")
    real.add_argument("--out", metavar="RUN_DIR", help="run folder for --train (default runs/real-<time>)")
    real.add_argument("--dry-run", action="store_true", help="do everything except send motion")
    real.add_argument("--max-speed", type=float, default=None, metavar="PCT",
                      help="override ratio cap in percent (default from the cell's safety table)")
    real.add_argument("--yes", action="store_true", help="do not ask before the first motion")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.runtime import run_command

    return run_command(args)
