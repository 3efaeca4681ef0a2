"""The hand-eye wrapper against synthetic poses with a known truth: every method, both setups."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.board import BoardSpec
from calibration.solve import (
    HAND_EYE_METHODS,
    METHODS,
    SolveError,
    pose_residuals,
    refine_by_reprojection,
    solve_hand_eye,
)
from calibration.transforms import invert, make_pose, perturb, pose_error

CAMERA = make_pose(
    Rotation.from_euler("xyz", [178.0, 1.5, -2.0], degrees=True).as_matrix(), [0.012, 0.41, 0.23]
)
BOARD_ON_FLANGE = make_pose(
    Rotation.from_euler("xyz", [180.0, 0.0, 4.0], degrees=True).as_matrix(), [-0.05, 0.008, 0.0175]
)
K = np.array([[617.0, 0, 320.0], [0, 617.0, 240.0], [0, 0, 1]])


def _views(count: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Board poses facing the camera at +-30 deg; the flange poses that put the board there."""
    rng = np.random.default_rng(seed)
    arm, camera = [], []
    for _ in range(count):
        tilt = Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True).as_matrix()
        base_from_board = make_pose(
            tilt @ CAMERA[:3, :3],
            [rng.uniform(-0.08, 0.08), rng.uniform(0.36, 0.48), rng.uniform(-0.25, -0.15)],
        )
        arm.append(base_from_board @ invert(BOARD_ON_FLANGE))
        camera.append(invert(CAMERA) @ base_from_board)
    return arm, camera


@pytest.mark.parametrize("method", METHODS)
def test_every_method_recovers_a_fixed_camera_from_exact_data(method: str) -> None:
    arm, camera = _views(12, seed=1)
    solution = solve_hand_eye(arm, camera, method, "eye_to_hand")
    assert pose_error(solution.fixed, CAMERA)[0] < 1e-6 and pose_error(solution.fixed, CAMERA)[1] < 1e-4
    assert pose_error(solution.mounted, BOARD_ON_FLANGE)[0] < 1e-6
    assert max(r.translation_mm for r in pose_residuals(solution, arm, camera)) < 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_every_method_recovers_an_arm_mounted_camera(method: str) -> None:
    flange_from_camera = make_pose(
        Rotation.from_euler("xyz", [3.0, -5.0, 90.0], degrees=True).as_matrix(), [0.03, 0.07, -0.02]
    )
    base_from_board = make_pose(np.eye(3), [0.02, 0.40, -0.375])
    rng = np.random.default_rng(2)
    arm, camera = [], []
    for _ in range(12):
        down = Rotation.from_euler("xyz", [180.0, 0, 0], degrees=True) * Rotation.from_euler(
            "xyz", rng.uniform(-30, 30, 3), degrees=True
        )
        a = make_pose(
            down.as_matrix(), [rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.5), rng.uniform(-0.05, 0.05)]
        )
        arm.append(a)
        camera.append(invert(a @ flange_from_camera) @ base_from_board)
    solution = solve_hand_eye(arm, camera, method, "eye_in_hand")
    assert pose_error(solution.mounted, flange_from_camera)[0] < 1e-6
    assert pose_error(solution.fixed, base_from_board)[0] < 1e-6


def test_swapping_the_direction_gives_a_wrong_camera_with_large_residuals() -> None:
    """Passing base->flange where flange->base is due (the classic mistake) must not look fine."""
    arm, camera = _views(12, seed=3)
    swapped = [invert(a) for a in arm]
    for method in METHODS:
        try:
            wrong = solve_hand_eye(swapped, camera, method)
        except SolveError:
            continue  # refusing outright is as good as a large residual
        assert pose_error(wrong.fixed, CAMERA)[0] > 50.0, method
        assert np.median([r.translation_mm for r in pose_residuals(wrong, swapped, camera)]) > 5.0, method


def test_noisy_views_residuals_reflect_the_noise_and_refinement_beats_closed_form() -> None:
    board = BoardSpec()
    corners = board.corner_points()
    arm, camera = _views(25, seed=4)
    rng = np.random.default_rng(5)
    images, noisy = [], []
    import cv2

    for c in camera:
        p = corners @ c[:3, :3].T + c[:3, 3]
        uv = (K @ p.T).T
        uv = uv[:, :2] / uv[:, 2:] + rng.normal(0.0, 0.2, (len(corners), 2))
        images.append(uv)
        _, rvec, tvec = cv2.solvePnP(corners, uv, K, None, flags=cv2.SOLVEPNP_IPPE)
        noisy.append(make_pose(cv2.Rodrigues(rvec)[0], tvec))
    closed = solve_hand_eye(arm, noisy, "park")
    residuals = pose_residuals(closed, arm, noisy, corners)
    assert 0.05 < np.median([r.translation_mm for r in residuals]) < 5.0
    refined = refine_by_reprojection(closed, arm, [corners] * len(arm), images, K)
    assert pose_error(refined.fixed, CAMERA)[0] < 0.5
    assert pose_error(refined.fixed, CAMERA)[0] < pose_error(closed.fixed, CAMERA)[0]
    assert pose_error(refined.fixed, CAMERA)[1] < 0.05


def test_a_camera_off_by_a_few_mm_shows_up_in_the_residuals() -> None:
    arm, camera = _views(10, seed=6)
    solution = solve_hand_eye(arm, camera, "shah")
    solution.fixed = perturb(solution.fixed, np.array([0.003, 0.0, 0.0]), np.zeros(3))
    assert np.median([r.translation_mm for r in pose_residuals(solution, arm, camera)]) == pytest.approx(
        3.0, abs=0.2
    )


def test_too_few_poses_and_unknown_methods_are_clear_errors() -> None:
    arm, camera = _views(2, seed=7)
    with pytest.raises(SolveError, match="at least 3"):
        solve_hand_eye(arm, camera, "park")
    arm, camera = _views(5, seed=7)
    with pytest.raises(SolveError, match="expected one of"):
        solve_hand_eye(arm, camera, "magic")
    with pytest.raises(SolveError, match="setup"):
        solve_hand_eye(arm, camera, "park", "sideways")  # type: ignore[arg-type]
    assert set(HAND_EYE_METHODS) < set(METHODS)
