"""Small rigid-transform helpers shared by the calibration modules (4x4 homogeneous matrices)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation


def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return pose


def from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    return make_pose(cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0], tvec)


def invert(pose: np.ndarray) -> np.ndarray:
    rotation = pose[:3, :3]
    return make_pose(rotation.T, -rotation.T @ pose[:3, 3])


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """The angle of a rotation matrix in degrees (0 for the identity)."""
    cos = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(translation error in mm, rotation error in degrees) between two poses of the same frame."""
    translation_mm = float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) * 1000.0)
    return translation_mm, rotation_angle_deg(estimate[:3, :3].T @ truth[:3, :3])


def perturb(pose: np.ndarray, translation: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """The pose moved by `translation` (m, parent frame) and turned by `rotvec` (rad, about its origin)."""
    rotation = Rotation.from_rotvec(rotvec).as_matrix() @ pose[:3, :3]
    return make_pose(rotation, pose[:3, 3] + translation)


def mean_pose(poses: list[np.ndarray]) -> np.ndarray:
    """The chordal mean rotation and the mean translation of several estimates of one pose."""
    rotation = Rotation.from_matrix(np.stack([p[:3, :3] for p in poses])).mean().as_matrix()
    return make_pose(rotation, np.mean([p[:3, 3] for p in poses], axis=0))


def to_vector(pose: np.ndarray) -> np.ndarray:
    """(rotation vector, translation) as a (6,) vector, for least squares."""
    return np.concatenate([Rotation.from_matrix(pose[:3, :3]).as_rotvec(), pose[:3, 3]])


def from_vector(vector: np.ndarray) -> np.ndarray:
    return make_pose(Rotation.from_rotvec(vector[:3]).as_matrix(), vector[3:])
