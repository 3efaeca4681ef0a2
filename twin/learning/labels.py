"""Q-learning targets and the loss at the executed action (VPG's rules, the paper's settings)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def executed_rotations(kind: str, rotation: int, num_rotations: int) -> list[int]:
    """Rotations trained for an action: a grasp also at 180 deg away (the parallel jaws are symmetric)."""
    if kind == "grasp":
        return [rotation, (rotation + num_rotations // 2) % num_rotations]
    return [rotation]


def has_future(success: bool, terminal: bool) -> bool:
    """VPG: no future reward when the action changed nothing (a failed push or grasp); none after the
    episode's last action either (the workspace is empty or an object left it)."""
    return success and not terminal


def target_value(reward: float, gamma: float, future_q: float | None) -> float:
    """y = r + gamma * max_a' Q(s', a'), or just r when there is no future."""
    return float(reward) if future_q is None else float(reward) + gamma * float(future_q)


def masked_max(q_maps: dict[str, np.ndarray], masks: dict[str, np.ndarray]) -> float:
    """max over both primitives, all rotations and the allowed pixels of the next state's Q-maps."""
    best = -np.inf
    for kind, q in q_maps.items():
        allowed = q[:, masks[kind]] if kind in masks else q.reshape(q.shape[0], -1)
        if allowed.size:
            best = max(best, float(allowed.max()))
    return best


def pixel_loss(q_maps: torch.Tensor, pixel: tuple[int, int], label: float) -> torch.Tensor:
    """Huber loss of the Q values at one pixel, summed over the trained rotations.

    q_maps: (K, H, W), one map per trained rotation; only q_maps[:, row, col] receives gradient.
    """
    row, col = pixel
    predicted = q_maps[:, row, col]
    return F.smooth_l1_loss(predicted, torch.full_like(predicted, float(label)), reduction="sum")
