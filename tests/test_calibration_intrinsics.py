"""Intrinsics from board views: a camera whose focal length and principal point differ from the
factory values by several pixels is measured to within a few tenths of a percent."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tools.board_views import render_board_view

from calibration.analysis import Sample
from calibration.board import BoardSpec
from calibration.detect import detect_board
from calibration.intrinsics import estimate_intrinsics, load_intrinsics, write_intrinsics
from calibration.transforms import make_pose
from twin.errors import ConfigError, TwinError
from twin.types import CameraIntrinsics

FACTORY = CameraIntrinsics(640, 480, 617.0, 617.0, 320.0, 240.0)
TRUE = CameraIntrinsics(640, 480, 609.5, 611.0, 316.2, 244.3)


def _samples(count: int) -> list[Sample]:
    rng = np.random.default_rng(3)
    spec = BoardSpec()
    samples = []
    while len(samples) < count:
        pose = make_pose(Rotation.from_euler("xyz", rng.uniform(-35, 35, 3), degrees=True).as_matrix(),
                         [rng.uniform(-0.12, 0.0), rng.uniform(-0.09, 0.0), rng.uniform(0.33, 0.5)])
        image = render_board_view(spec, TRUE, pose, noise_sigma=2.0, rng=rng)
        try:
            view = detect_board(image, spec, FACTORY, max_reprojection_px=10.0)
        except TwinError:
            continue
        samples.append(Sample(len(samples), np.zeros(6), np.eye(4), view, np.full(len(view.ids), np.nan)))
    return samples


def test_intrinsics_are_recovered_from_tilted_views(tmp_path) -> None:
    estimate, rms = estimate_intrinsics(_samples(15), FACTORY)
    assert rms < 0.5
    for name in ("fx", "fy", "cx", "cy"):  # corner detection on 16 mm squares biases fx by ~0.4 %
        assert getattr(estimate, name) == pytest.approx(getattr(TRUE, name), abs=3.0), name
    assert abs(estimate.fx - TRUE.fx) < abs(FACTORY.fx - TRUE.fx) / 2
    path = write_intrinsics(estimate, rms, 15, tmp_path / "intrinsics.json")
    assert load_intrinsics(path) == estimate


def test_too_few_views_and_bad_files_are_clear_errors(tmp_path) -> None:
    with pytest.raises(TwinError, match="at least 6"):
        estimate_intrinsics(_samples(3), FACTORY)
    bad = tmp_path / "intrinsics.json"
    bad.write_text('{"intrinsics": {"width": 640}}')
    with pytest.raises(ConfigError, match="intrinsics.json"):
        load_intrinsics(bad)
