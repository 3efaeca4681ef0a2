"""Whole calibration sessions for the command line: in the twin (scored against the hidden truth)
and on a real cell (HRSS controller + RealSense or the emulator's camera stream)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibration.board import BoardSpec
from calibration.calib_file import Calibration, save_calibration
from calibration.intrinsics import estimate_intrinsics
from calibration.pose_plan import PosePlanParams
from calibration.report import Thresholds, build_calibration, format_report, refusal_reasons
from calibration.routine import RoutineResult, run_routine
from calibration.sim_rig import SimErrors, build_sim_rig
from calibration.stillness import Clock
from calibration.transforms import pose_error
from calibration.verify import heightmap_shift, run_touch_test, touch_marker
from twin.config import CellConfig
from twin.interfaces import Camera, Robot
from twin.types import CameraIntrinsics

Progress = Callable[[str], None]


@dataclass
class CellHandles:
    """What a session drives: the robot and camera behind the interfaces, the routine's kinematics,
    its clock, the camera's intrinsics and serial."""

    robot: Robot
    camera: Camera
    kinematics: object
    clock: Clock
    intrinsics: CameraIntrinsics
    serial: str


def calibrate(
    cell: CellHandles,
    config: CellConfig,
    board: BoardSpec,
    seed: int,
    count: int,
    thresholds: Thresholds,
    force: bool,
    out: str | None,
    progress: Progress | None = None,
) -> tuple[RoutineResult, Calibration | None, list[str]]:
    """Run the routine; build the calibration (refused over threshold unless `force`) and save it to
    `out` when given. Returns the routine result, the calibration and the refusal reasons."""
    result = run_routine(
        cell.robot,
        cell.camera,
        cell.kinematics,
        config,
        board,
        cell.clock,
        seed,
        PosePlanParams(count=count),
        cell.intrinsics,
        progress,
    )
    reasons = refusal_reasons(result.analysis.summary, thresholds)
    calibration = None
    if not reasons or force:
        calibration = build_calibration(
            result.analysis, cell.intrinsics, board, cell.serial, thresholds, force
        )
        if out:
            save_calibration(calibration, out)
    return result, calibration, reasons


def sim_cell(config: CellConfig, board: BoardSpec, seed: int, errors: SimErrors | None = None):
    """The twin rig and its handles (the truth stays on the rig)."""
    rig = build_sim_rig(config, board, seed, errors or SimErrors())
    handles = CellHandles(rig.robot, rig.camera, rig.kinematics, rig.clock, config.camera.intrinsics, "sim")
    return rig, handles


def calibrate_in_sim(
    config: CellConfig,
    board: BoardSpec,
    seed: int,
    count: int,
    thresholds: Thresholds,
    force: bool,
    out: str | None,
    progress: Progress | None = None,
    intrinsics: CameraIntrinsics | None = None,
    errors: SimErrors | None = None,
) -> tuple[str, dict]:
    """The routine against the twin; (report text, figures including the error against the truth).
    `intrinsics` replaces the camera's own (e.g. from `twin calibrate intrinsics`); `errors` the
    injected errors (default SimErrors())."""
    start = time.perf_counter()
    rig, cell = sim_cell(config, board, seed, errors)
    if intrinsics is not None:
        cell.intrinsics = intrinsics
    try:
        result, calibration, reasons = calibrate(
            cell, config, board, seed, count, thresholds, force, out, progress
        )
    finally:
        rig.close()
    solved = result.analysis.chosen.solution.fixed
    error_mm, error_deg = pose_error(solved, rig.true_camera_pose)
    size = config.workspace.heightmap_size
    shift_px, height_mm = heightmap_shift(solved, rig.true_camera_pose, config.workspace.bounds, size)
    figures = {
        "mode": "sim",
        "seed": seed,
        "error_mm": error_mm,
        "error_deg": error_deg,
        "heightmap_shift_px": shift_px,
        "heightmap_height_error_mm": height_mm,
        "method": result.analysis.chosen.name,
        "residuals": result.analysis.summary,
        "depth_scale": result.analysis.depth_scale,
        "views": len(result.samples),
        "skipped": len(result.skipped),
        "disagreeing": result.analysis.disagreeing,
        "configured_error_mm": pose_error(config.camera.pose, rig.true_camera_pose)[0],
        "configured_error_deg": pose_error(config.camera.pose, rig.true_camera_pose)[1],
        "accepted": not reasons,
        "refused": reasons if calibration is None else [],
        "saved": out if calibration is not None and out else None,
        "sim_s": rig.clock.now(),
        "wall_s": time.perf_counter() - start,
    }
    return format_report(result.analysis, result.skipped), figures


def verify_in_sim(
    config: CellConfig, calibration: Calibration, seed: int, count: int, progress: Progress | None = None
) -> dict:
    """Both touch tests in the twin whose hidden camera pose belongs to `seed`, scored against the
    truth: the marker test's gap is the true tool tip (MuJoCo's tcp site) against the marker."""
    rig, cell = sim_cell(config, calibration.board, seed)
    true_tip: list[np.ndarray] = []
    try:
        marker = touch_marker(
            cell.robot,
            cell.camera,
            cell.kinematics,
            config,
            calibration,
            cell.clock,
            rig.marker,
            on_hover=lambda: true_tip.append(rig.world.data.site("tcp").xpos.copy()),
        )
        figures = run_touch_test(
            cell.robot,
            cell.camera,
            cell.kinematics,
            config,
            calibration,
            cell.clock,
            seed + 1000,
            count,
            progress,
        )
    finally:
        rig.close()
    gap = true_tip[0] - rig.true_marker_centre
    error_mm, error_deg = pose_error(calibration.camera_pose, rig.true_camera_pose)
    shift_px, _ = heightmap_shift(
        calibration.camera_pose,
        rig.true_camera_pose,
        config.workspace.bounds,
        config.workspace.heightmap_size,
    )
    return {
        "mode": "sim",
        "seed": seed,
        **figures,
        "marker_xy_error_mm": float(np.linalg.norm(gap[:2]) * 1000.0),
        "marker_height_error_mm": float((gap[2] - marker["hover_m"]) * 1000.0),
        "marker_located_error_mm": float(
            np.linalg.norm(np.subtract(marker["marker_target"], rig.true_marker_centre)) * 1000.0
        ),
        "error_mm": error_mm,
        "error_deg": error_deg,
        "heightmap_shift_px": shift_px,
    }


def intrinsics_from_tour(
    cell: CellHandles,
    config: CellConfig,
    board: BoardSpec,
    seed: int,
    count: int,
    progress: Progress | None = None,
) -> dict:
    """Visit a calibration tour and estimate the intrinsics from its views."""
    result = run_routine(
        cell.robot,
        cell.camera,
        cell.kinematics,
        config,
        board,
        cell.clock,
        seed,
        PosePlanParams(count=count),
        cell.intrinsics,
        progress,
    )
    estimate, rms = estimate_intrinsics(result.samples, cell.intrinsics)
    factory = cell.intrinsics
    return {
        "intrinsics": {
            "fx": estimate.fx,
            "fy": estimate.fy,
            "cx": estimate.cx,
            "cy": estimate.cy,
            "width": estimate.width,
            "height": estimate.height,
        },
        "factory": {"fx": factory.fx, "fy": factory.fy, "cx": factory.cx, "cy": factory.cy},
        "difference_px": float(np.max(np.abs(estimate.matrix - factory.matrix))),
        "rms_px": rms,
        "views": len(result.samples),
        "estimate": estimate,
    }
