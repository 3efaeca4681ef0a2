"""`twin ik`: joints (deg) that put a frame at a controller-style pose, or a one-line reason why not."""

from __future__ import annotations

import argparse
import json
import math

from twin.argtypes import FINITE
from twin.commands.fk import add_common_arguments, joint_vector, make_kinematics
from twin.errors import TwinError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("ik", help="inverse kinematics: X Y Z A B C -> joints (deg)")
    parser.add_argument(
        "--xyzabc",
        nargs=6,
        type=FINITE,
        required=True,
        metavar=("X", "Y", "Z", "A", "B", "C"),
        help="target pose in the Base frame: X Y Z in mm, A B C in deg, R = Rz(C) Ry(B) Rx(A)",
    )
    parser.add_argument(
        "--seed-deg",
        nargs=6,
        type=FINITE,
        metavar=("J1", "J2", "J3", "J4", "J5", "J6"),
        help="current joints in degrees: the solution nearest them is returned (default home)",
    )
    add_common_arguments(parser, default_frame="tool0")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np  # here, not at import: `twin --help` loads every command module

    from twin.poses import xyzabc_to_matrix

    kinematics = make_kinematics(args)
    try:
        target = xyzabc_to_matrix(args.xyzabc[:3], args.xyzabc[3:])
    except ValueError as error:
        raise TwinError(f"--xyzabc: {error}") from None
    seed = None if args.seed_deg is None else joint_vector(kinematics, args.seed_deg, "--seed-deg")
    q = kinematics.ik(target, frame=args.frame, q_current=seed)
    joints_deg = [round(math.degrees(v), 6) + 0.0 for v in np.asarray(q)]
    if args.json:
        print(json.dumps({"joints_deg": joints_deg}))
    else:
        print(f"joints for {args.frame} at that pose: " + " ".join(f"{v:.4f}" for v in joints_deg) + " deg")
    return 0
