"""`twin robot`: a technician's view of the HRSS controller: status, reset, home, move, jog.

Every motion is checked against the cell's safety limits before it is sent, runs at the override
given by --speed (never above the cell's safety.max_override_pct), and asks for confirmation
unless --yes is given.
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from twin.argtypes import FINITE, PERCENT, integer
from twin.errors import TwinError

if TYPE_CHECKING:  # numpy loads when the command runs, not for `twin --help`
    import numpy as np


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("robot", help="inspect and move the real arm through its controller")
    _shared_options(parser, DEFAULTS)
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    status = actions.add_parser("status",
                                help="connection, modes, alarms, joints, tool pose (FK and controller)")
    reset = actions.add_parser("reset",
                               help="clear the controller's alarms (ControllerReset); the arm does not move")
    home = actions.add_parser("home", help="PTP to the cell's home joints")
    move = actions.add_parser("move", help="PTP to absolute joints")
    move.add_argument(
        "--deg", type=FINITE, nargs=6, required=True, metavar=("J1", "J2", "J3", "J4", "J5", "J6")
    )
    jog = actions.add_parser("jog", help="PTP one joint by a relative angle")
    jog.add_argument("--joint", type=integer(1, 6), required=True, metavar="N", help="1..6")
    jog.add_argument("--deg", type=FINITE, required=True, help="relative angle in degrees")
    for action in (status, reset, home, move, jog):  # before or after the action: both work
        _shared_options(action, dict.fromkeys(DEFAULTS, argparse.SUPPRESS))
    parser.set_defaults(func=run)


DEFAULTS = {"robot": None, "ports": "1503,1504,1505", "cell": None, "speed": None, "protocol": None,
            "yes": False, "json": False}


def _shared_options(parser: argparse.ArgumentParser, defaults: dict) -> None:
    """The options every action takes. The actions get them too, with SUPPRESSed defaults so that
    a value given before the action is not reset by the action's parser:
    `twin robot --robot HOST --json status` and `twin robot status --robot HOST --json` agree."""
    parser.add_argument("--robot", metavar="HOST", default=defaults["robot"],
                        help="HRSS controller address (required)")
    parser.add_argument("--ports", default=defaults["ports"],
                        help="command,event,file ports (default 1503,1504,1505)")
    parser.add_argument("--cell", default=defaults["cell"],
                        help="cell config TOML (default: the shipped twin/data/cell.toml)")
    parser.add_argument("--speed", type=PERCENT, default=defaults["speed"], metavar="PCT",
                        help="override ratio (default and maximum: the cell's cap)")
    parser.add_argument("--protocol", metavar="FILE", default=defaults["protocol"],
                        help="TOML overriding HRSS protocol assumptions")
    parser.add_argument("--yes", action="store_true", default=defaults["yes"],
                        help="do not ask before moving")
    parser.add_argument("--json", action="store_true", default=defaults["json"], help="print one JSON object")


def parse_ports(text: str) -> tuple[int, int, int]:
    try:
        ports = tuple(int(p) for p in text.split(","))
    except ValueError:
        ports = ()
    if len(ports) != 3 or not all(0 < p < 65536 for p in ports):
        raise TwinError(f"--ports {text!r}: expected three ports COMMAND,EVENT,FILE such as 1503,1504,1505")
    return ports  # type: ignore[return-value]


def _tool_pose(kinematics, q: np.ndarray) -> dict:
    from twin.poses import matrix_to_xyzabc

    xyz, abc = matrix_to_xyzabc(kinematics.fk(q, frame="tool0"))
    return {"xyz_mm": [round(float(v), 2) for v in xyz], "abc_deg": [round(float(v), 3) for v in abc]}


def run(args: argparse.Namespace) -> int:
    if not args.robot:  # not argparse's required=True: it may come after the action
        raise TwinError("--robot HOST is required (the HRSS controller's address)")
    import numpy as np

    from twin.config import load_cell_config
    from twin.real.confirm import confirm_motion
    from twin.real.hrss_robot import HRSSRobot

    config = load_cell_config(args.cell)
    ports = parse_ports(args.ports)
    options = {}
    if args.protocol:
        from twin.real.hrss_client import ClientSettings
        from twin.real.hrss_protocol import load_assumptions

        options["client"] = ClientSettings(assumptions=load_assumptions(args.protocol))
    robot = HRSSRobot.from_config(args.robot, config, ports, override_pct=args.speed, **options)
    kinematics = robot.safety.kinematics
    with robot:
        if args.action == "reset":
            robot.client.clear_alarms()
        elif args.action != "status":
            q_now = robot.joint_positions()
            if args.action == "home":
                target = np.radians(config.robot.home_deg)
            elif args.action == "move":
                target = np.radians(args.deg)
            else:
                target = q_now.copy()
                target[args.joint - 1] += np.radians(args.deg)
            # The path alone (slowly), before asking; move_to checks it again at the real pace.
            robot.safety.check_joint_trajectory(np.array([1e3]), target[None, :], q_start=q_now)
            from_deg = np.round(np.degrees(q_now), 2).tolist()
            to_deg = np.round(np.degrees(target), 2).tolist()
            confirm_motion(
                f"move the arm from {from_deg} to {to_deg} deg at {robot.settings.override_pct} %?", args.yes
            )
            robot.enable()
            robot.move_to(target)
        status = robot.status()
        report = status.as_dict() | {"tool0": _tool_pose(kinematics, np.radians(status.joints_deg))}
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:>14}: {value}")
    return 0
