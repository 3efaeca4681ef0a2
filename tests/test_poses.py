"""Free-joint qpos <-> 4x4 transforms, batched (twin.poses), against MuJoCo's own conversions."""

import mujoco
import numpy as np

from twin.poses import free_qpos_to_poses, poses_to_free_qpos


def test_batched_qpos_to_poses_is_mujocos_rotation_of_each_quaternion():
    qpos = np.random.default_rng(0).normal(size=(5, 3, 7))  # quaternions of any length and sign
    poses = free_qpos_to_poses(qpos)
    assert poses.shape == (5, 3, 4, 4)
    for index in np.ndindex(5, 3):
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, qpos[index][3:] / np.linalg.norm(qpos[index][3:]))
        np.testing.assert_allclose(poses[index][:3, :3], rotation.reshape(3, 3), atol=1e-12)
        np.testing.assert_array_equal(poses[index][:3, 3], qpos[index][:3])
        np.testing.assert_array_equal(poses[index][3], [0.0, 0.0, 0.0, 1.0])


def test_poses_to_qpos_and_back_keeps_the_transforms():
    poses = free_qpos_to_poses(np.random.default_rng(1).normal(size=(4, 7)))
    np.testing.assert_allclose(free_qpos_to_poses(poses_to_free_qpos(poses)), poses, atol=1e-12)
