"""The analysis on exact synthetic views: the held-out split, the depth-scale check (a camera whose
depth reads 3 % short), and a corrupted view showing up in its own per-pose residual."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.analysis import Sample, analyse, split_held_out
from calibration.board import BoardSpec
from calibration.detect import BoardView
from calibration.transforms import invert, make_pose, perturb, pose_error
from twin.types import CameraIntrinsics

INTRINSICS = CameraIntrinsics(640, 480, 617.0, 617.0, 320.0, 240.0)
CAMERA = make_pose(
    Rotation.from_euler("xyz", [179.0, 1.0, 2.0], degrees=True).as_matrix(), [0.01, 0.43, 0.22]
)
MOUNT = make_pose(
    Rotation.from_euler("xyz", [160.0, 0.0, 0.0], degrees=True).as_matrix(), [-0.06, 0.02, 0.04]
)


def _samples(count: int, depth_gain: float = 1.0, seed: int = 0) -> list[Sample]:
    rng = np.random.default_rng(seed)
    board = BoardSpec()
    points = board.corner_points()
    samples = []
    for index in range(count):
        tilt = Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True).as_matrix()
        base_from_board = make_pose(
            CAMERA[:3, :3] @ tilt,
            [rng.uniform(-0.07, 0.07), rng.uniform(0.38, 0.5), rng.uniform(-0.25, -0.15)],
        )
        cam_from_board = invert(CAMERA) @ base_from_board
        p = points @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
        uv = p @ INTRINSICS.matrix.T
        view = BoardView(np.arange(len(points)), uv[:, :2] / uv[:, 2:], points, cam_from_board, 0.0)
        samples.append(
            Sample(index, np.zeros(6), base_from_board @ invert(MOUNT), view, p[:, 2] * depth_gain)
        )
    return samples


def test_every_fifth_view_is_held_out_and_few_views_hold_none_out() -> None:
    assert [i for i, h in enumerate(split_held_out(25)) if h] == [2, 7, 12, 17, 22]
    assert not any(split_held_out(9))


def test_exact_views_give_the_exact_camera_and_zero_residuals() -> None:
    analysis = analyse(_samples(20), INTRINSICS)
    mm, deg = pose_error(analysis.chosen.solution.fixed, CAMERA)
    assert mm < 1e-3 and deg < 1e-4
    assert analysis.summary["max_mm"] < 1e-3 and analysis.summary["heldout_px"] < 1e-3
    assert analysis.held_out == [2, 7, 12, 17]
    assert analysis.depth_scale == pytest.approx(1.0, abs=1e-9)


def test_a_camera_reading_depth_short_gets_its_depth_scale() -> None:
    analysis = analyse(_samples(20, depth_gain=0.97), INTRINSICS)
    assert analysis.depth_scale == pytest.approx(1 / 0.97, rel=1e-6)
    assert analysis.summary["depth_median_mm"] > 5.0  # ~3 % of 0.4 m, before the scale is applied


def test_one_bad_view_stands_out_in_its_per_pose_residual() -> None:
    samples = _samples(20)
    bad = samples[5]
    bad.base_from_flange = perturb(bad.base_from_flange, np.array([0.004, 0.0, 0.0]), np.zeros(3))
    analysis = analyse(samples, INTRINSICS)
    residuals = {p["index"]: p["translation_mm"] for p in analysis.per_pose}
    assert residuals[5] > 2.0
    assert np.median([v for k, v in residuals.items() if k != 5]) < 0.5
