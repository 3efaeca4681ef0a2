"""From sampled views to a chosen camera pose and the figures that say how far to trust it.

Every OpenCV method is solved on the solve set (the views not held out), then the best is refined by
reprojection; the candidate that predicts the held-out views' corners best (RMS pixels) wins.
Pixels are what the camera measures; per-pose mm/deg residuals are reported too, but they carry
PnP's weak depth of each single view and choose poorly. Methods that fail or land far from the
winner are flagged, never silently dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration.detect import BoardView
from calibration.solve import (
    METHODS,
    HandEyeSolution,
    SolveError,
    pose_residuals,
    refine_by_reprojection,
    solve_hand_eye,
)
from calibration.transforms import invert, pose_error
from twin.errors import TwinError
from twin.types import CameraIntrinsics

HELD_OUT_EVERY = 5  # every fifth view is kept out of the solve and used to check it
DISAGREE_MM = 5.0
DISAGREE_DEG = 0.5


@dataclass
class Sample:
    """One still arm pose: measured joints, the flange pose from kinematics, the board view, and the
    camera's depth at each detected corner (metres, NaN where it measured nothing)."""

    index: int
    joints: np.ndarray
    base_from_flange: np.ndarray
    view: BoardView
    corner_depths: np.ndarray


@dataclass
class MethodResult:
    name: str
    solution: HandEyeSolution | None = None
    heldout_median_mm: float = float("nan")
    heldout_median_deg: float = float("nan")
    heldout_px: float = float("nan")  # RMS reprojection of the held-out views' corners: the choice
    failure: str = ""


@dataclass
class Analysis:
    chosen: MethodResult
    methods: list[MethodResult]
    held_out: list[int]  # sample indices not used in the solve
    per_pose: list[dict]
    summary: dict[str, float]
    depth_scale: float
    disagreeing: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def split_held_out(count: int, every: int = HELD_OUT_EVERY) -> list[bool]:
    """Mark every `every`-th view held out, starting in the middle of the first group."""
    return [count >= 2 * every and i % every == every // 2 for i in range(count)]


def _score(
    solution: HandEyeSolution, samples: list[Sample], camera_matrix: np.ndarray
) -> tuple[float, float, float]:
    """Median residuals (mm, deg) and the RMS reprojection error (px) over `samples`."""
    residuals = [
        pose_residuals(solution, [s.base_from_flange], [s.view.cam_from_board], s.view.object_points)[0]
        for s in samples
    ]
    squared = [_reprojection_px(solution, s, camera_matrix) ** 2 * len(s.view.ids) for s in samples]
    return (
        float(np.median([r.translation_mm for r in residuals])),
        float(np.median([r.rotation_deg for r in residuals])),
        float(np.sqrt(np.sum(squared) / sum(len(s.view.ids) for s in samples))),
    )


def _reprojection_px(solution: HandEyeSolution, sample: Sample, camera_matrix: np.ndarray) -> float:
    cam_from_board = invert(solution.fixed) @ sample.base_from_flange @ solution.mounted
    p = sample.view.object_points @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
    uv = (camera_matrix @ p.T).T
    uv = uv[:, :2] / uv[:, 2:]
    return float(np.sqrt(np.mean(np.sum((uv - sample.view.image_points) ** 2, axis=1))))


def _depth_check(solution: HandEyeSolution, samples: list[Sample]) -> tuple[float, float]:
    """(depth scale = true/measured by least squares, median |measured - predicted| in mm)."""
    predicted, measured = [], []
    for s in samples:
        cam_from_board = invert(solution.fixed) @ s.base_from_flange @ solution.mounted
        z = (s.view.object_points @ cam_from_board[:3, :3].T + cam_from_board[:3, 3])[:, 2]
        ok = np.isfinite(s.corner_depths) & (s.corner_depths > 0)
        predicted.append(z[ok])
        measured.append(s.corner_depths[ok])
    predicted, measured = np.concatenate(predicted), np.concatenate(measured)
    if len(measured) == 0:
        return 1.0, float("nan")
    scale = float(predicted @ measured / (measured @ measured))
    return scale, float(np.median(np.abs(measured - predicted)) * 1000.0)


def analyse(samples: list[Sample], intrinsics: CameraIntrinsics) -> Analysis:
    """Solve with every method, choose by held-out reprojection, and compute the per-pose figures."""
    held = split_held_out(len(samples))
    solve_set = [s for s, h in zip(samples, held, strict=True) if not h]
    check_set = [s for s, h in zip(samples, held, strict=True) if h] or solve_set
    arm = [s.base_from_flange for s in solve_set]
    measured = [s.view.cam_from_board for s in solve_set]
    camera_matrix = intrinsics.matrix
    results: list[MethodResult] = []
    for name in METHODS:
        try:
            solution = solve_hand_eye(arm, measured, name)
        except SolveError as error:  # one failed method must not stop the others
            results.append(MethodResult(name, failure=str(error)))
            continue
        results.append(MethodResult(name, solution, *_score(solution, check_set, camera_matrix)))
    closed_form = [r for r in results if r.solution is not None]
    if not closed_form:
        raise TwinError(
            "every hand-eye method failed: " + "; ".join(f"{r.name}: {r.failure}" for r in results)
        )
    seed = min(closed_form, key=lambda r: r.heldout_px)
    try:
        refined = refine_by_reprojection(
            seed.solution,
            arm,
            [s.view.object_points for s in solve_set],
            [s.view.image_points for s in solve_set],
            camera_matrix,
        )
        results.append(MethodResult(refined.method, refined, *_score(refined, check_set, camera_matrix)))
    except SolveError as error:
        results.append(MethodResult(f"{seed.name}+reprojection", failure=str(error)))
    candidates = [r for r in results if r.solution is not None]
    chosen = min(candidates, key=lambda r: r.heldout_px)

    disagreeing, warnings = [], []
    spread_mm, spread_deg = 0.0, 0.0  # how far the agreeing methods lie from the chosen pose
    for r in results:
        if r.solution is None:
            warnings.append(f"method {r.name} failed: {r.failure}")
            continue
        mm, deg = pose_error(r.solution.fixed, chosen.solution.fixed)
        if mm > DISAGREE_MM or deg > DISAGREE_DEG:
            disagreeing.append(r.name)
        else:
            spread_mm, spread_deg = max(spread_mm, mm), max(spread_deg, deg)
    if disagreeing:
        warnings.append(
            f"methods {', '.join(disagreeing)} disagree with {chosen.name} by more than "
            f"{DISAGREE_MM} mm or {DISAGREE_DEG} deg"
        )

    per_pose = []
    for s, h in zip(samples, held, strict=True):
        r = pose_residuals(
            chosen.solution, [s.base_from_flange], [s.view.cam_from_board], s.view.object_points
        )[0]
        per_pose.append(
            {
                "index": s.index,
                "held_out": h,
                "translation_mm": r.translation_mm,
                "rotation_deg": r.rotation_deg,
                "corners": len(s.view.ids),
                "reprojection_px": _reprojection_px(chosen.solution, s, camera_matrix),
            }
        )
    depth_scale, depth_median_mm = _depth_check(chosen.solution, samples)
    translation = [p["translation_mm"] for p in per_pose]
    rotation = [p["rotation_deg"] for p in per_pose]
    summary = {
        "median_mm": float(np.median(translation)),
        "max_mm": float(np.max(translation)),
        "median_deg": float(np.median(rotation)),
        "max_deg": float(np.max(rotation)),
        "heldout_median_mm": chosen.heldout_median_mm,
        "heldout_median_deg": chosen.heldout_median_deg,
        "heldout_px": chosen.heldout_px,
        "reprojection_px": float(np.median([p["reprojection_px"] for p in per_pose])),
        "depth_median_mm": depth_median_mm if np.isfinite(depth_median_mm) else 0.0,
        "consensus_spread_mm": spread_mm,
        "consensus_spread_deg": spread_deg,
    }
    return Analysis(
        chosen,
        results,
        [s.index for s, h in zip(samples, held, strict=True) if h],
        per_pose,
        summary,
        depth_scale,
        disagreeing,
        warnings,
    )
