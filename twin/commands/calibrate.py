"""`twin calibrate`: hand-eye calibration of the fixed camera with a ChArUco board on the gripper.

twin calibrate board --out board.pdf          printable board at true scale (+ its parameters)
twin calibrate --mode sim --seed 3 [--json]   the whole routine in the twin, scored against the truth
twin calibrate --mode real --robot HOST --out calibration.json
twin calibrate intrinsics [--out FILE]        fx, fy, cx, cy from board views
twin calibrate verify --calibration FILE      touch test at fresh poses
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from twin.argtypes import PERCENT, POSITIVE, SEED, integer

ACTIONS = ("run", "board", "intrinsics", "verify")
ARUCO_DICTIONARIES = (  # OpenCV's predefined ones (cv2.aruco.DICT_*), listed without importing cv2
    *(f"DICT_{n}X{n}_{count}" for n in (4, 5, 6, 7) for count in (50, 100, 250, 1000)),
    "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11", "DICT_ARUCO_MIP_36h12",
)


def _board_size(text: str) -> tuple[int, int]:
    try:
        columns, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"board squares {text!r}: expected COLUMNSxROWS, e.g. 8x6") from None
    return columns, rows


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate",
        help="hand-eye calibration of the camera (board on the gripper)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "action",
        nargs="?",
        choices=ACTIONS,
        default="run",
        help="run (default): calibrate; board: write the board; intrinsics; verify",
    )
    parser.add_argument("--mode", choices=["sim", "real"], default="sim")
    parser.add_argument("--cell", help="cell config TOML (default: the shipped twin/data/cell.toml)")
    parser.add_argument("--seed", type=SEED, default=0, help="twin scene and pose-plan seed")
    parser.add_argument("--poses", type=integer(8, 500), default=25,
                        help="number of calibration poses (default 25)")
    parser.add_argument(
        "--out",
        help="output file: the calibration JSON (run), board PNG/PDF (board), intrinsics JSON (intrinsics)",
    )
    parser.add_argument("--calibration", metavar="FILE", help="calibration file to verify")
    parser.add_argument(
        "--intrinsics",
        metavar="FILE",
        help="intrinsics from `twin calibrate intrinsics --out` (default: the camera's own)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object, last")
    parser.add_argument("--force", action="store_true", help="save a calibration even over the thresholds")
    parser.add_argument("--max-residual-mm", type=POSITIVE, default=2.0,
                        help="median per-pose residual limit")
    parser.add_argument("--max-residual-deg", type=POSITIVE, default=0.3,
                        help="median rotation residual limit")
    board = parser.add_argument_group("board")
    board.add_argument("--squares", type=_board_size, default=(8, 6), metavar="CxR", help="default 8x6")
    board.add_argument("--square-mm", type=POSITIVE, default=16.0)
    board.add_argument("--marker-mm", type=POSITIVE, default=12.0)
    board.add_argument("--dictionary", default="DICT_4X4_50", choices=ARUCO_DICTIONARIES, metavar="DICT",
                       help="an OpenCV ArUco dictionary (default DICT_4X4_50)")
    board.add_argument("--dpi", type=integer(72, 2400), default=600, help="board image resolution")
    real = parser.add_argument_group("real mode")
    real.add_argument("--robot", metavar="HOST", help="HRSS controller address")
    real.add_argument("--robot-ports", default="1503,1504,1505", metavar="CMD,EVENT,FILE")
    real.add_argument("--camera", default="realsense", help="realsense[:SERIAL] | bag:FILE | emulator[:PORT]")
    real.add_argument("--max-speed", type=PERCENT, default=None, metavar="PCT", help="override ratio percent")
    real.add_argument("--yes", action="store_true", help="do not ask before the first motion")
    parser.set_defaults(func=run)


def _board(args: argparse.Namespace):
    from calibration.board import BoardSpec

    return BoardSpec(
        args.squares[0], args.squares[1], args.square_mm / 1000.0, args.marker_mm / 1000.0, args.dictionary
    )


def _progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _emit(args: argparse.Namespace, figures: dict, text: str = "") -> None:
    if text:
        print(text)
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            if not isinstance(value, dict | list):
                print(f"{key}: {value:.4f}" if isinstance(value, float) else f"{key}: {value}")


def run(args: argparse.Namespace) -> int:
    from twin.config import load_cell_config
    from twin.errors import ConfigError

    unused = args.action in ("board", "intrinsics") or (args.action, args.mode) == ("verify", "sim")
    if args.intrinsics and unused:  # intrinsics estimates them; board and a sim verify take none
        raise ConfigError(f"--intrinsics {args.intrinsics}: `twin calibrate {args.action}"
                          f"{' --mode sim' if args.action == 'verify' else ''}` does not use intrinsics; "
                          f"they are for `twin calibrate run` and `verify --mode real`")
    config = load_cell_config(args.cell)
    if args.action == "board":
        return _write_board(args)
    if args.action == "verify":
        return _verify(args, config)
    if args.mode == "real":
        return _real(args, config)
    if args.action == "intrinsics":
        return _intrinsics_sim(args, config)
    return _calibrate_sim(args, config)


def _write_board(args: argparse.Namespace) -> int:
    from calibration.board import write_board
    from twin.errors import TwinError

    if not args.out:
        raise TwinError("board: --out FILE.pdf or FILE.png is required")
    spec = _board(args)
    path = write_board(spec, args.out, args.dpi)
    _emit(
        args,
        {
            "out": str(path),
            **spec.to_dict(),
            "width_mm": spec.size[0] * 1000,
            "height_mm": spec.size[1] * 1000,
            "dpi": args.dpi,
        },
    )
    return 0


def _intrinsics_file(args: argparse.Namespace):
    """The intrinsics the user estimated, or None for the camera's own."""
    if not args.intrinsics:
        return None
    from calibration.intrinsics import load_intrinsics

    return load_intrinsics(args.intrinsics)


def _thresholds(args: argparse.Namespace):
    import dataclasses

    from calibration.report import Thresholds

    return dataclasses.replace(Thresholds(), median_mm=args.max_residual_mm, median_deg=args.max_residual_deg)


def _calibrate_sim(args: argparse.Namespace, config) -> int:
    from calibration.report import CalibrationRefused
    from calibration.session import calibrate_in_sim

    text, figures = calibrate_in_sim(
        config,
        _board(args),
        args.seed,
        args.poses,
        _thresholds(args),
        args.force,
        args.out,
        _progress,
        _intrinsics_file(args),
    )
    _emit(args, figures, text)
    if figures["refused"]:
        raise CalibrationRefused(
            "calibration refused: " + "; ".join(figures["refused"]) + " (use --force to save it anyway)"
        )
    return 0


def _intrinsics_sim(args: argparse.Namespace, config) -> int:
    from calibration.session import intrinsics_from_tour, sim_cell

    rig, cell = sim_cell(config, _board(args), args.seed)
    try:
        figures = intrinsics_from_tour(cell, config, _board(args), args.seed, args.poses, _progress)
    finally:
        rig.close()
    _save_intrinsics(args, figures)
    return 0


def _save_intrinsics(args: argparse.Namespace, figures: dict) -> None:
    from calibration.intrinsics import write_intrinsics

    estimate = figures.pop("estimate")
    if args.out:
        write_intrinsics(estimate, figures["rms_px"], figures["views"], args.out)
        figures["saved"] = args.out
    _emit(args, figures)


def _verify(args: argparse.Namespace, config) -> int:
    from calibration.calib_file import load_calibration
    from calibration.session import verify_in_sim
    from twin.errors import TwinError

    if not args.calibration:
        raise TwinError("verify: --calibration FILE is required")
    calibration = load_calibration(args.calibration)
    calibration.check_matches(intrinsics=config.camera.intrinsics)
    if args.mode == "real":
        return _real(args, config, calibration)
    _emit(args, verify_in_sim(config, calibration, args.seed, 6, _progress))
    return 0


def _real(args: argparse.Namespace, config, calibration=None) -> int:
    """The same routine through the HRSS driver and a real camera, behind real mode's guards
    (twin.real.cell): confirmation before the servo goes on, the override cap, and any link failure
    or error stops the arm."""
    from calibration.session import CellHandles, calibrate, intrinsics_from_tour
    from calibration.stillness import WallClock
    from calibration.verify import run_touch_test
    from twin.commands.robot import parse_ports
    from twin.errors import TwinError
    from twin.real.cell import GuardedRobot, StopSignal, open_camera
    from twin.real.confirm import confirm_motion
    from twin.real.hrss_robot import HRSSRobot

    if not args.robot:
        raise TwinError("--mode real needs --robot HOST (the HRSS controller)")
    robot = HRSSRobot.from_config(
        args.robot, config, parse_ports(args.robot_ports), override_pct=args.max_speed
    )
    camera = open_camera(args.camera, args.robot)
    try:
        with robot:
            stop = StopSignal(lambda reason: robot.stop())
            robot.client.on_failure(stop.trip)
            frame = camera.read()
            serial = getattr(camera, "serial", None)
            if calibration is not None:
                calibration.check_matches(intrinsics=frame.intrinsics, serial=serial)
            what = "the touch tests" if calibration is not None else f"{args.poses} calibration poses"
            confirm_motion(
                f"Move the real arm through {what} at {robot.settings.override_pct} % speed?", args.yes
            )
            robot.enable()  # servo on only once the operator agreed; the guard then asks no more
            guarded = GuardedRobot(robot, stop, assume_yes=True, dry_run=False)
            cell = CellHandles(
                guarded,
                camera,
                robot.safety.kinematics,
                WallClock(),
                _intrinsics_file(args) or frame.intrinsics,
                str(serial or "unknown"),
            )
            if calibration is not None:
                figures = {
                    "mode": "real",
                    **_real_marker_touch(args, guarded, camera, cell, config, calibration),
                }
                figures.update(
                    run_touch_test(
                        guarded,
                        camera,
                        cell.kinematics,
                        config,
                        calibration,
                        cell.clock,
                        args.seed,
                        6,
                        _progress,
                    )
                )
                _emit(args, figures)
                return 0
            if args.action == "intrinsics":
                figures = intrinsics_from_tour(cell, config, _board(args), args.seed, args.poses, _progress)
                _save_intrinsics(args, figures)
                return 0
            return _real_calibration(args, config, cell, calibrate)
    finally:
        close = getattr(camera, "close", None)
        if close:
            close()


def _real_marker_touch(args: argparse.Namespace, robot, camera, cell, config, calibration) -> dict:
    """Hover the tool tip over the table marker for the operator to judge; skipped without a marker."""
    from calibration.board import TableMarker
    from calibration.verify import MarkerNotFoundError, touch_marker

    def pause() -> None:
        if sys.stdin.isatty() and not args.yes:
            input("tool tip hovering 10 mm above the marker centre as the camera sees it: look, then Enter ")
        else:
            time.sleep(2.0)

    try:
        return touch_marker(
            robot, camera, cell.kinematics, config, calibration, cell.clock, TableMarker(), pause
        )
    except MarkerNotFoundError as error:
        _progress(f"marker touch test skipped: {error}")
        return {"marker_touch": "skipped"}


def _real_calibration(args: argparse.Namespace, config, cell, calibrate) -> int:
    from calibration.report import CalibrationRefused, format_report

    out = args.out or "calibration.json"
    result, calibration, reasons = calibrate(
        cell, config, _board(args), args.seed, args.poses, _thresholds(args), args.force, out, _progress
    )
    figures = {
        "mode": "real",
        "method": result.analysis.chosen.name,
        "residuals": result.analysis.summary,
        "depth_scale": result.analysis.depth_scale,
        "views": len(result.samples),
        "skipped": len(result.skipped),
        "accepted": not reasons,
        "saved": out if calibration is not None else None,
    }
    _emit(args, figures, format_report(result.analysis, result.skipped))
    if calibration is None:
        raise CalibrationRefused(
            "calibration refused: " + "; ".join(reasons) + " (use --force to save it anyway)"
        )
    return 0
