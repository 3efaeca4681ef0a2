"""`twin run`: the policy acting on the simulated cell or on the real one; only --mode differs."""

from __future__ import annotations

import argparse
import pkgutil
from pathlib import Path
from typing import TYPE_CHECKING

from twin.argtypes import COUNT, PERCENT, PORT, SEED
from twin.errors import ConfigError

if TYPE_CHECKING:
    from viewer.sinks import SinkLauncher


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run a policy on the simulated or the real cell")
    parser.add_argument("--mode", choices=["sim", "real"], default="sim")
    parser.add_argument("--cell", help="cell config TOML (default: the shipped twin/data/cell.toml)")
    parser.add_argument("--policy", default="learned", choices=shipped_policies())
    parser.add_argument("--checkpoint", help="policy checkpoint (default: the shipped model)")
    parser.add_argument("--scenario", default="static-medium",
                        help="a name (see `twin scenarios`) or a twin-arrangement/1 JSON file")
    parser.add_argument("--episodes", type=COUNT, default=1)
    parser.add_argument("--seed", type=SEED, default=0)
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
    viewing.add_argument("--viewer-port", type=PORT, default=8080)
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
    real.add_argument("--max-speed", type=PERCENT, default=None, metavar="PCT",
                      help="override ratio cap in percent (default from the cell's safety table)")
    real.add_argument("--yes", action="store_true", help="do not ask before the first motion")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """--mode real goes to twin.real.cell, --mode sim to twin.runtime; both print the summary."""
    from twin.runtime import RunSettings, print_summary

    settings = RunSettings(policy=args.policy, checkpoint=args.checkpoint, cell=args.cell,
                           scenario=args.scenario, episodes=args.episodes, seed=args.seed)
    if args.mode == "real":
        from twin.commands.robot import parse_ports
        from twin.real.cell import RealSettings, run_real

        real = RealSettings(
            robot=_require(args.robot, "--robot HOST", "the HRSS controller's address"),
            calibration=_require(args.calibration, "--calibration FILE", "twin calibrate writes one"),
            ports=parse_ports(args.robot_ports), camera=args.camera, train=args.train, out=args.out,
            dry_run=args.dry_run, max_speed=args.max_speed, assume_yes=args.yes)
        summary = run_real(settings, real, sink_launcher(args))
    else:
        from twin.runtime import run_sim

        summary = run_sim(settings, sink_launcher(args))
    print_summary(summary, as_json=args.json)
    return 0


def shipped_policies() -> list[str]:
    """twin.policies.policy_names(), read off the folder without importing the package (numpy), so
    that `twin --help` stays fast."""
    folder = Path(__file__).resolve().parents[1] / "policies"
    return sorted(info.name for info in pkgutil.iter_modules([str(folder)]) if info.name != "base")


def _require(value: str | None, option: str, why: str) -> str:
    if not value:
        raise ConfigError(f"--mode real needs {option} ({why})")
    return value


def sink_launcher(args: argparse.Namespace) -> SinkLauncher | None:
    """The viewers and recorder the flags ask for, for the runtime to start (None: neither)."""
    from viewer.sink import SinkRequest
    from viewer.sinks import SinkLauncher

    request = SinkRequest(viewer=args.viewer, host=args.viewer_host, port=args.viewer_port,
                          optional=args.viewer_optional, control=args.viewer_control,
                          allow_remote=args.viewer_allow_remote, record=args.record, cell=args.cell,
                          mode=args.mode)
    return SinkLauncher(request) if request.wanted else None
