"""The whole routine in the twin: the hidden camera pose is found to well under a millimetre, and
heightmaps built with it match those built with the true pose."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from calibration.board import BoardSpec  # noqa: E402
from calibration.pose_plan import PosePlanParams  # noqa: E402
from calibration.routine import run_routine  # noqa: E402
from calibration.sim_rig import build_sim_rig  # noqa: E402
from calibration.transforms import pose_error  # noqa: E402
from calibration.verify import heightmap_shift  # noqa: E402
from twin.config import load_cell_config  # noqa: E402
from twin.perception import make_heightmaps, object_centres  # noqa: E402

CONFIG = load_cell_config()
BOARD = BoardSpec()


@pytest.fixture(scope="module")
def calibrated():
    rig = build_sim_rig(CONFIG, BOARD, seed=7)
    result = run_routine(rig.robot, rig.camera, rig.kinematics, rig.config, BOARD, rig.clock, seed=7,
                         plan_params=PosePlanParams(count=14))
    yield rig, result
    rig.close()


def test_the_hidden_camera_pose_is_recovered(calibrated) -> None:
    rig, result = calibrated
    configured_mm, _ = pose_error(CONFIG.camera.pose, rig.true_camera_pose)
    assert configured_mm > 5.0  # the routine really started from a wrong pose
    solved = result.analysis.chosen.solution
    mm, deg = pose_error(solved.fixed, rig.true_camera_pose)
    assert mm < 1.0 and deg < 0.1
    assert pose_error(solved.mounted, rig.true_board_mount)[0] < 1.0
    assert len(result.samples) >= 12
    assert result.analysis.summary["heldout_px"] < 0.5
    assert abs(result.analysis.depth_scale - 1.0) < 0.01


def test_the_arm_ends_where_it_started_and_never_sampled_moving(calibrated) -> None:
    rig, result = calibrated
    world = rig.world
    assert np.allclose(world.data.qpos[world.arm_qpos_adr], np.radians(CONFIG.robot.park_deg), atol=2e-3)
    for sample in result.samples:  # joints averaged over a still window match the pose planned
        assert np.degrees(np.abs(sample.joints - result.poses[sample.index].joints)).max() < 0.2


def test_heightmaps_with_the_calibrated_pose_match_the_truth_within_a_pixel(calibrated) -> None:
    rig, result = calibrated
    solved = result.analysis.chosen.solution.fixed
    size = CONFIG.workspace.heightmap_size
    shift, height_mm = heightmap_shift(solved, rig.true_camera_pose, CONFIG.workspace.bounds, size)
    assert shift < 1.0 and height_mm < 1.0
    rig.world.reset("static-easy", 7)
    frame = rig.camera.camera.read()
    truth = make_heightmaps(frame, rig.true_camera_pose, CONFIG.workspace.bounds, size)
    estimate = make_heightmaps(frame, solved, CONFIG.workspace.bounds, size)
    true_centres = np.array(object_centres(truth.depth))
    estimated = np.array(object_centres(estimate.depth))
    assert len(true_centres) == len(estimated) >= 3
    distances = np.linalg.norm(true_centres[:, None, :] - estimated[None, :, :], axis=2).min(axis=1)
    assert distances.max() <= 1.0
    on_objects = truth.depth > 0.005
    assert np.median(np.abs(truth.depth - estimate.depth)[on_objects]) < 0.001
    # The configured (uncalibrated) pose would be off by many pixels.
    assert heightmap_shift(CONFIG.camera.pose, rig.true_camera_pose, CONFIG.workspace.bounds, size)[0] > 5.0


class _CappedLens:
    """The camera with its lens cap on: frames come, the board never shows."""

    def __init__(self, camera) -> None:
        self.camera = camera

    def read(self):
        import dataclasses

        frame = self.camera.read()
        return dataclasses.replace(frame, rgb=np.zeros_like(frame.rgb))


def test_a_board_never_seen_stops_after_the_first_round_with_the_reason() -> None:
    from calibration.routine import FIRST_ROUND
    from twin.errors import TwinError

    rig = build_sim_rig(CONFIG, BOARD, seed=1)
    try:
        with pytest.raises(TwinError, match=r"only 0 of 8 poses .* not found: 0 corners"):
            run_routine(rig.robot, _CappedLens(rig.camera), rig.kinematics, rig.config, BOARD, rig.clock,
                        seed=1, plan_params=PosePlanParams(count=25))
        assert FIRST_ROUND == 8
        world = rig.world
        assert np.allclose(world.data.qpos[world.arm_qpos_adr], np.radians(CONFIG.robot.park_deg), atol=2e-3)
    finally:
        rig.close()
