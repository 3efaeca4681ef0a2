"""The printable board and its detection: true scale, pose from a synthetic view, clear failures."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation
from tools.board_views import render_board_view

from calibration.board import BoardSpec, write_board
from calibration.detect import BoardNotFoundError, detect_board
from calibration.transforms import make_pose, pose_error
from twin.errors import ConfigError
from twin.types import CameraIntrinsics

INTRINSICS = CameraIntrinsics(640, 480, 617.0, 617.0, 320.0, 240.0)


def test_png_is_at_true_scale(tmp_path) -> None:
    spec = BoardSpec(squares_x=5, squares_y=4, square_length=0.02, marker_length=0.015)
    path = write_board(spec, tmp_path / "board.png", dpi=300)
    image = Image.open(path)
    dpi = image.info["dpi"][0]
    grey = np.asarray(image)
    row = grey[grey.shape[0] // 2]
    dark = np.flatnonzero(row < 128)
    width_m = (dark[-1] - dark[0] + 1) / dpi * 0.0254  # outermost black squares span the board width
    assert width_m == pytest.approx(spec.size[0], abs=0.0005)


def test_pdf_is_written_atomically_and_other_suffixes_are_refused(tmp_path) -> None:
    path = write_board(BoardSpec(), tmp_path / "board.pdf", dpi=150)
    assert path.read_bytes().startswith(b"%PDF")
    assert [p.name for p in tmp_path.iterdir()] == ["board.pdf"]
    with pytest.raises(ConfigError, match="board.jpg"):
        write_board(BoardSpec(), tmp_path / "board.jpg")


def test_bad_board_parameters_are_named() -> None:
    with pytest.raises(ConfigError, match="marker_length"):
        BoardSpec(marker_length=0.02, square_length=0.017)
    with pytest.raises(ConfigError, match="DICT_NOPE"):
        BoardSpec(dictionary="DICT_NOPE")


@pytest.mark.parametrize("seed", range(4))
def test_detected_pose_matches_the_drawn_pose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    spec = BoardSpec()
    truth = make_pose(
        Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True).as_matrix(),
        [rng.uniform(-0.1, 0.0), rng.uniform(-0.08, 0.0), rng.uniform(0.38, 0.46)],
    )
    view = detect_board(
        render_board_view(spec, INTRINSICS, truth, noise_sigma=2.0, rng=rng), spec, INTRINSICS
    )
    assert len(view.ids) >= 15
    assert view.reprojection_px < 0.5
    mm, deg = pose_error(view.cam_from_board, truth)
    assert mm < 3.0 and deg < 1.0
    assert np.allclose(view.object_points, spec.corner_points()[view.ids])


def test_board_not_found_is_a_clear_error() -> None:
    empty = np.full((480, 640, 3), 120, np.uint8)
    with pytest.raises(BoardNotFoundError, match="not found: 0 corners"):
        detect_board(empty, BoardSpec(), INTRINSICS)


def test_a_board_mostly_outside_the_image_is_refused() -> None:
    spec = BoardSpec()
    off_image = make_pose(np.eye(3), [0.30, 0.20, 0.42])  # only a corner of the board is in view
    image = render_board_view(spec, INTRINSICS, off_image)
    with pytest.raises(BoardNotFoundError, match="need at least"):
        detect_board(image, spec, INTRINSICS)
