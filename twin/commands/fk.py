"""`twin fk`: the controller-style pose (X Y Z mm, A B C deg in the Base frame) of a frame at joints.

Also holds the arguments and joint checks that `twin ik` shares.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from twin.argtypes import FINITE, number
from twin.errors import TwinError

if TYPE_CHECKING:  # numpy, and MuJoCo behind twin.poses, load when the command runs, not for --help
    import numpy as np

CLI_FRAMES = ("tool0", "flange", "tcp")


def add_common_arguments(parser: argparse.ArgumentParser, default_frame: str) -> None:
    parser.add_argument(
        "--frame",
        choices=CLI_FRAMES,
        default=default_frame,
        help=f"which frame the pose is of (default {default_frame})",
    )
    parser.add_argument(
        "--tcp-offset",
        type=number(0, 0.5),
        default=None,
        metavar="M",
        help="flange to the jaw-tip centre in metres (default: the cell file's robot.tcp_offset)",
    )
    parser.add_argument("--cell", help="cell config TOML (default: the shipped twin/data/cell.toml)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def make_kinematics(args: argparse.Namespace):
    from twin.config import load_cell_config
    from twin.kinematics import Kinematics

    tcp_offset = (
        args.tcp_offset if args.tcp_offset is not None else load_cell_config(args.cell).robot.tcp_offset
    )
    try:
        return Kinematics(tcp_offset)
    except ValueError as error:
        raise TwinError(f"--tcp-offset: {error}") from None


def joint_vector(kinematics, degrees: Sequence[float], option: str) -> np.ndarray:
    """Joints in radians from degrees typed by a user, refusing any outside the arm's limits."""
    import numpy as np

    q = np.radians(np.asarray(degrees, dtype=float))
    for name, value, lower, upper in zip(
        kinematics.joint_names, q, kinematics.lower, kinematics.upper, strict=True
    ):
        if not math.isfinite(value) or not (lower - 1e-9 <= value <= upper + 1e-9):
            raise TwinError(
                f"{option}: {name} = {math.degrees(value):g} deg is outside its limits "
                f"{math.degrees(lower):g}..{math.degrees(upper):g} deg"
            )
    return q


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("fk", help="forward kinematics: joints (deg) -> X Y Z A B C")
    parser.add_argument(
        "--deg",
        nargs=6,
        type=FINITE,
        required=True,
        metavar=("J1", "J2", "J3", "J4", "J5", "J6"),
        help="joint angles in degrees (negative values as typed: --deg 0 0 0 0 -90 0)",
    )
    add_common_arguments(parser, default_frame="tool0")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.poses import matrix_to_xyzabc

    kinematics = make_kinematics(args)
    q = joint_vector(kinematics, args.deg, "--deg")
    xyz, abc = matrix_to_xyzabc(kinematics.fk(q, args.frame))
    xyz_mm, abc_deg = [round(float(v), 4) for v in xyz], [round(float(v), 4) + 0.0 for v in abc]
    if args.json:
        print(json.dumps({"xyz_mm": xyz_mm, "abc_deg": abc_deg}))
    else:
        joints = " ".join(f"{math.degrees(v):g}" for v in q)
        print(f"{args.frame} at joints ({joints}) deg, in the Base frame:")
        print(
            "  X {:.3f}  Y {:.3f}  Z {:.3f} mm   A {:.3f}  B {:.3f}  C {:.3f} deg".format(*xyz_mm, *abc_deg)
        )
    return 0
