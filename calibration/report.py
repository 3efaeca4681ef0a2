"""Turning an analysis into a calibration (or a refusal with its reasons) and into readable figures."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from calibration.analysis import Analysis
from calibration.board import BoardSpec
from calibration.calib_file import Calibration
from calibration.transforms import pose_error
from twin.errors import RuntimeFault
from twin.types import CameraIntrinsics


class CalibrationRefused(RuntimeFault):
    """The residuals say the solve cannot be trusted; nothing was written (use --force to keep it)."""


@dataclass(frozen=True)
class Thresholds:
    """Residual limits for accepting a calibration. A good ChArUco hand-eye reaches ~0.3-1 mm and
    ~0.1 deg per pose (industrial_calibration, Zivid); beyond these the heightmaps shift by pixels."""

    median_mm: float = 2.0
    median_deg: float = 0.3
    heldout_mm: float = 2.5
    heldout_deg: float = 0.4
    reprojection_px: float = 1.5


def refusal_reasons(summary: dict[str, float], thresholds: Thresholds) -> list[str]:
    checks = [
        ("median_mm", thresholds.median_mm, "median per-pose residual", "mm"),
        ("median_deg", thresholds.median_deg, "median per-pose rotation residual", "deg"),
        ("heldout_median_mm", thresholds.heldout_mm, "held-out median residual", "mm"),
        ("heldout_median_deg", thresholds.heldout_deg, "held-out median rotation residual", "deg"),
        ("reprojection_px", thresholds.reprojection_px, "median reprojection error", "px"),
    ]
    return [
        f"{label} {summary[key]:.3f} {unit} is over the limit {limit} {unit}"
        for key, limit, label, unit in checks
        if not summary[key] <= limit
    ]


def build_calibration(
    analysis: Analysis,
    intrinsics: CameraIntrinsics,
    board: BoardSpec,
    camera_serial: str,
    thresholds: Thresholds,
    force: bool = False,
) -> Calibration:
    """The calibration to save; raise CalibrationRefused with every reason unless `force`."""
    reasons = refusal_reasons(analysis.summary, thresholds)
    if reasons and not force:
        raise CalibrationRefused(
            "calibration refused: " + "; ".join(reasons) + " (use --force to save it anyway)"
        )
    chosen = analysis.chosen.solution
    methods = {}
    for result in analysis.methods:
        if result.solution is None:
            methods[result.name] = {"failed": result.failure}
            continue
        mm, deg = pose_error(result.solution.fixed, chosen.fixed)
        methods[result.name] = {
            "error_to_chosen_mm": mm,
            "error_to_chosen_deg": deg,
            "heldout_median_mm": result.heldout_median_mm,
            "heldout_median_deg": result.heldout_median_deg,
            "heldout_px": result.heldout_px,
        }
    return Calibration(
        camera_pose=chosen.fixed,
        flange_from_board=chosen.mounted,
        intrinsics=intrinsics,
        depth_scale=analysis.depth_scale,
        method=analysis.chosen.name,
        residuals=dict(analysis.summary),
        board=board,
        camera_serial=camera_serial,
        date=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        poses=analysis.per_pose,
        methods=methods,
        accepted=not reasons,
        forced=bool(reasons),
    )


def format_report(analysis: Analysis, skipped: list[str] = ()) -> str:
    """Human-readable figures: the per-pose table, every method against the chosen one, the checks,
    and why any pose gave no view."""
    lines = [f"skipped {reason}" for reason in skipped] + [
        f"{'pose':>4} {'set':>8} {'corners':>7} {'mm':>7} {'deg':>7} {'px':>6}"
    ]
    for p in analysis.per_pose:
        lines.append(
            f"{p['index']:>4} {'held-out' if p['held_out'] else 'solve':>8} {p['corners']:>7} "
            f"{p['translation_mm']:>7.3f} {p['rotation_deg']:>7.3f} {p['reprojection_px']:>6.2f}"
        )
    lines.append(
        f"{'method':<24} {'held-out px':>11} {'mm':>7} {'deg':>7} {'vs chosen mm':>12} {'deg':>7}"
    )
    chosen = analysis.chosen.solution
    for r in analysis.methods:
        if r.solution is None:
            lines.append(f"{r.name:<24} failed: {r.failure}")
            continue
        mm, deg = pose_error(r.solution.fixed, chosen.fixed)
        mark = (
            " (chosen)" if r is analysis.chosen else (" DISAGREES" if r.name in analysis.disagreeing else "")
        )
        lines.append(
            f"{r.name:<24} {r.heldout_px:>11.3f} {r.heldout_median_mm:>7.3f} {r.heldout_median_deg:>7.3f} "
            f"{mm:>12.2f} {deg:>7.3f}{mark}"
        )
    s = analysis.summary
    lines.append(
        f"residuals: median {s['median_mm']:.3f} mm / {s['median_deg']:.3f} deg, max {s['max_mm']:.3f} mm / "
        f"{s['max_deg']:.3f} deg; held-out median {s['heldout_median_mm']:.3f} mm / "
        f"{s['heldout_median_deg']:.3f} deg over {len(analysis.held_out)} poses"
    )
    lines.append(
        f"consensus: methods that agree lie within {s['consensus_spread_mm']:.2f} mm / "
        f"{s['consensus_spread_deg']:.3f} deg of the chosen pose; held-out reprojection "
        f"{s['heldout_px']:.3f} px"
    )
    lines.append(
        f"depth check: scale {analysis.depth_scale:.4f} (true/measured), "
        f"median depth error {s['depth_median_mm']:.2f} mm"
    )
    lines.extend(f"warning: {w}" for w in analysis.warnings)
    return "\n".join(lines)
