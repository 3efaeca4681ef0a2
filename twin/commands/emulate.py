"""`twin emulate`: a virtual cell on loopback that speaks the HRSS controller protocol.

Starts the controller emulator (twin.real.emulator) with its own MuJoCo cell and camera stream,
prints its ports (as one JSON line with --json, so scripts can read them), then a status line until
Ctrl-C or --duration. Faults are injected with --fault (see twin/real/emulator/faults.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from twin.argtypes import PORT_OR_ANY, SEED, integer, number
from twin.errors import TwinError

HRSS_MODES = {"t1": 0, "aut": 1, "t2": 2, "ext": 3}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "emulate", help="run the HRSS controller emulator with its own simulated cell"
    )
    parser.add_argument("--cell", help="cell config TOML (default: the shipped twin/data/cell.toml)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=PORT_OR_ANY, default=1503, help="command port (0 = any free port)")
    parser.add_argument("--event-port", type=PORT_OR_ANY, default=1504)
    parser.add_argument("--file-port", type=PORT_OR_ANY, default=1505)
    parser.add_argument("--camera-port", type=PORT_OR_ANY, default=1506)
    parser.add_argument(
        "--scenario", default="static-easy", help="scene of the emulated cell (twin scenarios)"
    )
    parser.add_argument("--seed", type=SEED, default=0)
    parser.add_argument(
        "--log", default="emulator-commands.jsonl", help="JSONL log of every command received"
    )
    parser.add_argument(
        "--hrss-mode", choices=sorted(HRSS_MODES), default="ext", help="pendant mode (default ext)"
    )
    parser.add_argument(
        "--operator-level", type=integer(0, 65535),
        help="GetPermissions level that grants operator rights (default: any)",
    )
    parser.add_argument("--protocol", metavar="FILE", help="TOML overriding HRSS protocol assumptions")
    parser.add_argument("--no-camera", action="store_true", help="no camera stream")
    parser.add_argument("--no-camera-noise", action="store_true", help="exact depth (no D415 noise model)")
    parser.add_argument("--board", action="store_true",
                        help="mount the ChArUco board of `twin calibrate` (its default board) on the "
                        "gripper, to rehearse `twin calibrate --mode real` (not for runs: it is in the way)")
    parser.add_argument(
        "--camera-shift",
        type=number(-0.5, 0.5),
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="metres the camera sits off the config",
    )
    parser.add_argument(
        "--camera-tilt",
        type=number(-45, 45),
        nargs=3,
        metavar=("R", "P", "Y"),
        help="degrees the camera is tilted off it",
    )
    parser.add_argument("--friction-scale", type=number(0.1, 10),
                        help="object friction relative to the twin's")
    parser.add_argument(
        "--fault", action="append", default=[], metavar="SPEC", help="KIND[=VALUE][@N|@motion+S], repeatable"
    )
    parser.add_argument("--duration", type=number(0), help="stop after this many seconds")
    parser.add_argument("--json", action="store_true", help="print the ports as one JSON line first")
    parser.set_defaults(func=run)


def _settings(args: argparse.Namespace):
    import dataclasses

    from twin.real.emulator import CellDifferences, EmulatorSettings, Fault
    from twin.real.hrss_protocol import ProtocolAssumptions, load_assumptions

    differences = CellDifferences()
    if args.camera_shift is not None:
        differences = dataclasses.replace(differences, camera_shift_m=tuple(args.camera_shift))
    if args.camera_tilt is not None:
        differences = dataclasses.replace(differences, camera_tilt_deg=tuple(args.camera_tilt))
    if args.friction_scale is not None:
        differences = dataclasses.replace(differences, friction_scale=args.friction_scale)
    return EmulatorSettings(
        host=args.host,
        ports=(args.port, args.event_port, args.file_port),
        camera_port=args.camera_port,
        scenario=args.scenario,
        seed=args.seed,
        log_path=Path(args.log),
        hrss_mode=HRSS_MODES[args.hrss_mode],
        operator_level=args.operator_level,
        camera=not args.no_camera,
        camera_noise=not args.no_camera_noise,
        differences=differences,
        faults=tuple(Fault.parse(spec) for spec in args.fault),
        assumptions=load_assumptions(args.protocol) if args.protocol else ProtocolAssumptions(),
        board=args.board,
    )


def run(args: argparse.Namespace) -> int:
    from twin.config import load_cell_config
    from twin.real.emulator import Emulator

    settings = _settings(args)
    emulator = Emulator(load_cell_config(args.cell), settings)
    with emulator:
        info = {
            "host": settings.host,
            "ports": list(emulator.ports),
            "camera_port": emulator.camera_port if settings.camera else None,
            "scenario": settings.scenario,
            "seed": settings.seed,
            "log": str(settings.log_path),
            "board": settings.board,
        }
        if args.json:
            print(json.dumps(info), flush=True)
        else:
            camera = f", camera {emulator.camera_port}" if settings.camera else ""
            print(
                f"twin emulate: HRSS emulator on {settings.host} ports "
                f"{'/'.join(map(str, emulator.ports))}{camera}; scenario {settings.scenario} "
                f"seed {settings.seed}{'; calibration board on the gripper' if settings.board else ''}; "
                f"logging commands to {settings.log_path}",
                flush=True,
            )
        start = time.monotonic()
        told_lag = 0.0
        while args.duration is None or time.monotonic() - start < args.duration:
            if emulator.cell.failure is not None:
                raise TwinError(f"emulator stopped: {emulator.cell.failure}")
            told_lag = _say_if_behind(emulator.cell.lag_s, told_lag)
            if sys.stderr.isatty():
                print(f"\r{emulator.status_line()}", end="", file=sys.stderr, flush=True)
            time.sleep(0.5)
        if sys.stderr.isatty():
            print(file=sys.stderr)
    return 0


LAG_WARNING_S = 0.25  # another warning once the cell fell this much further behind


def _say_if_behind(lag_s: float, told_s: float) -> float:
    """Warn on stderr when the emulated cell fell behind real time (a busy CPU: its physics could
    not keep pace, so its arm and gripper ran slower than a real cell's), once per LAG_WARNING_S
    more; returns the lag told so far."""
    if lag_s - told_s < LAG_WARNING_S:
        return told_s
    start = "\n" if sys.stderr.isatty() else ""
    print(f"{start}twin emulate: warning: the emulated cell is {lag_s:.2f} s behind real time (a busy CPU); "
          f"its arm and gripper move slower than a real cell's", file=sys.stderr, flush=True)
    return lag_s
