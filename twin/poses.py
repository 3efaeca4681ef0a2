"""HIWIN controller poses and MuJoCo free-joint qpos <-> 4x4 transforms.

The HRSS controller reports and accepts a Cartesian pose as X Y Z in millimetres and A B C in
degrees, read as R = Rz(C) Ry(B) Rx(A) (HIWIN's SDK sample Home pose matched this order). The rest of
the project works in metres and 4x4 homogeneous matrices in the Base frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from twin.config import rotation_from_rpy

_GIMBAL_EPS = 1e-9


def xyzabc_to_matrix(xyz_mm: Sequence[float], abc_deg: Sequence[float]) -> np.ndarray:
    """4x4 transform (metres) from HIWIN X Y Z (mm) and A B C (deg), R = Rz(C) Ry(B) Rx(A)."""
    xyz = np.asarray(xyz_mm, dtype=float)
    abc = np.asarray(abc_deg, dtype=float)
    if xyz.shape != (3,) or abc.shape != (3,) or not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(abc))):
        raise ValueError(
            f"pose X Y Z = {list(xyz_mm)}, A B C = {list(abc_deg)}: expected 3 + 3 finite numbers"
        )
    pose = np.eye(4)
    pose[:3, :3] = rotation_from_rpy(np.radians(abc))
    pose[:3, 3] = xyz / 1000.0
    return pose


def matrix_to_xyzabc(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X Y Z mm, A B C deg) of a 4x4 transform in metres; A and C in (-180, 180], B in [-90, 90].

    At B = +-90 deg (gimbal lock) only C - A (or C + A) is defined: A is then reported as 0.
    """
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4):
        raise ValueError(f"pose of shape {pose.shape}: expected a 4x4 matrix")
    rot = pose[:3, :3]
    cos_b = math.hypot(rot[0, 0], rot[1, 0])
    b = math.atan2(-rot[2, 0], cos_b)
    if cos_b > _GIMBAL_EPS:
        a = math.atan2(rot[2, 1], rot[2, 2])
        c = math.atan2(rot[1, 0], rot[0, 0])
    else:
        a = 0.0
        c = math.atan2(-rot[0, 1], rot[1, 1])
    abc = np.degrees([a, b, c])
    abc[np.isclose(abc, -180.0, atol=1e-9)] = 180.0
    return pose[:3, 3] * 1000.0, abc


def top_down_pose(position: Sequence[float], phi: float) -> np.ndarray:
    """4x4 tool pose (tool0/tcp convention: z = approach) pointing straight down at a Base-frame
    position, with the jaws closing along (cos phi, sin phi) in the Base xy-plane (tool y axis).
    At phi = 0 this is the orientation of the home pose (A 180, B 0, C 90)."""
    c, s = math.cos(phi), math.sin(phi)
    pose = np.eye(4)
    pose[:3, 0] = (-s, c, 0.0)
    pose[:3, 1] = (c, s, 0.0)
    pose[:3, 2] = (0.0, 0.0, -1.0)
    pose[:3, 3] = position
    return pose


def free_qpos_to_poses(qpos: np.ndarray) -> np.ndarray:
    """(..., 7) free-joint qpos (position, quaternion wxyz, not necessarily of unit length) ->
    (..., 4, 4) transforms.

    mju_quat2Mat's rotation, computed for all quaternions at once: called once per quaternion it
    cost the loop ~0.34 ms for a batch of the arm's joint states (39 states x 10 objects; now
    ~0.1 ms), ~0.5 % of a motion's CPU time."""
    qpos = np.asarray(qpos, dtype=float)
    w, x, y, z = np.moveaxis(qpos[..., 3:] / np.linalg.norm(qpos[..., 3:], axis=-1, keepdims=True), -1, 0)
    poses = np.zeros((*qpos.shape[:-1], 4, 4))
    poses[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    poses[..., 0, 1] = 2.0 * (x * y - w * z)
    poses[..., 0, 2] = 2.0 * (x * z + w * y)
    poses[..., 1, 0] = 2.0 * (x * y + w * z)
    poses[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    poses[..., 1, 2] = 2.0 * (y * z - w * x)
    poses[..., 2, 0] = 2.0 * (x * z - w * y)
    poses[..., 2, 1] = 2.0 * (y * z + w * x)
    poses[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    poses[..., :3, 3] = qpos[..., :3]
    poses[..., 3, 3] = 1.0
    return poses


def poses_to_free_qpos(poses: np.ndarray) -> np.ndarray:
    """(..., 4, 4) transforms -> (..., 7) free-joint qpos (position, quaternion wxyz)."""
    rotations = np.ascontiguousarray(poses[..., :3, :3], dtype=float).reshape(-1, 9)
    quaternions = np.empty((len(rotations), 4))
    for rotation, quaternion in zip(rotations, quaternions, strict=True):
        mujoco.mju_mat2Quat(quaternion, rotation)
    return np.concatenate([poses[..., :3, 3], quaternions.reshape(*poses.shape[:-2], 4)], axis=-1)
