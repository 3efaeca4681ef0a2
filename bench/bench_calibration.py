"""Calibration accuracy in the twin: the whole routine (`twin calibrate --mode sim`) over 10 seeds.

    .venv/bin/python bench/bench_calibration.py [--seeds 0-9] [--poses 25]

Each seed hides a different true camera pose (the configured one moved by ~2 cm / 2 deg per axis),
glues the board a little off its nominal mount, and injects image noise, the D415 depth noise,
joint-encoder noise and quantisation and a 3 mm tool-offset error ("brief" setting). A second
setting adds joint zero offsets (mastering errors, 0.02 deg per joint), which the twin's perfect
arm otherwise lacks. Reports per seed and the medians: camera pose error against the truth (mm,
deg), the heightmap shift it causes (pixels), residuals, wall and simulated time.
Not a test: prints and saves bench/results/calibration.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from benchlib import RESULTS_DIR, write_result  # noqa: E402

from calibration.board import BoardSpec  # noqa: E402
from calibration.report import Thresholds  # noqa: E402
from calibration.session import calibrate_in_sim  # noqa: E402
from calibration.sim_rig import SimErrors  # noqa: E402
from twin.config import load_cell_config  # noqa: E402

RESULTS = RESULTS_DIR / "calibration.json"
SETTINGS = {"brief": SimErrors(), "with_joint_zero_offsets": SimErrors(joint_zero_deg=0.02)}


def _seeds(text: str) -> list[int]:
    if "-" in text:
        low, high = (int(v) for v in text.split("-"))
        return list(range(low, high + 1))
    return [int(v) for v in text.split(",")]


def _summary(runs: list[dict]) -> dict:
    def median(key: str) -> float:
        return float(np.median([r[key] for r in runs]))

    summary = {
        "median_error_mm": median("error_mm"),
        "median_error_deg": median("error_deg"),
        "max_error_mm": float(max(r["error_mm"] for r in runs)),
        "max_error_deg": float(max(r["error_deg"] for r in runs)),
        "median_heightmap_shift_px": median("heightmap_shift_px"),
        "max_heightmap_shift_px": float(max(r["heightmap_shift_px"] for r in runs)),
        "median_configured_error_mm": median("configured_error_mm"),
        "median_heldout_px": float(np.median([r["residuals"]["heldout_px"] for r in runs])),
        "median_views": median("views"),
        "median_wall_s": median("wall_s"),
        "median_sim_s": median("sim_s"),
    }
    summary["target_met"] = bool(
        summary["median_error_mm"] <= 1.0
        and summary["median_error_deg"] <= 0.1
        and summary["max_heightmap_shift_px"] < 1.0
    )
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=_seeds, default=list(range(10)))
    parser.add_argument("--poses", type=int, default=25)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    config = load_cell_config()
    board = BoardSpec()
    results = {}
    for name, errors in SETTINGS.items():
        runs = []
        for seed in args.seeds:
            _, figures = calibrate_in_sim(
                config, board, seed, args.poses, Thresholds(), True, None, errors=errors
            )
            runs.append(figures)
            print(
                f"{name} seed {seed}: error {figures['error_mm']:.3f} mm {figures['error_deg']:.4f} deg, "
                f"heightmap shift {figures['heightmap_shift_px']:.3f} px, {figures['method']}, "
                f"views {figures['views']}, {figures['wall_s']:.1f} s",
                flush=True,
            )
        results[name] = {
            "errors_injected": dataclasses.asdict(errors),
            "summary": _summary(runs),
            "runs": runs,
        }
        print(
            name, {k: round(v, 4) if isinstance(v, float) else v for k, v in results[name]["summary"].items()}
        )
    record = {
        "bench": "calibration",
        "seeds": args.seeds,
        "poses": args.poses,
        "board": board.to_dict(),
        "target": "median <= 1 mm and <= 0.1 deg; heightmap shift < 1 px (brief setting)",
        "settings": results,
    }
    write_result(args.out, record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
