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


def bounded(future_q: float, gamma: float, max_reward: float = 1.0) -> float:
    """max Q(s') clipped to [0, max_reward / (1 - gamma)], the most any future of rewards in
    [0, max_reward] is worth: an over-estimate bootstrapped into the label (a grasp Q of 4.4 where 2 is
    the bound, seen in training) then stays out of every label after it."""
    return min(max(float(future_q), 0.0), max_reward / (1.0 - gamma))


def masked_max(q_maps: dict[str, np.ndarray], masks: dict[str, np.ndarray]) -> float:
    """max over both primitives, all rotations and the allowed pixels of the next state's Q-maps."""
    best = -np.inf
    for kind, q in q_maps.items():
        allowed = q[:, masks[kind]] if kind in masks else q.reshape(q.shape[0], -1)
        if allowed.size:
            best = max(best, float(allowed.max()))
    return best


def huber_at_pixels(q_rows: torch.Tensor, pixels: list[tuple[int, int]],
                    labels: list[float]) -> tuple[torch.Tensor, torch.Tensor]:
    """Huber loss of map i of q_rows (N, H, W) at pixels[i] against labels[i], summed, and the (N,)
    values there; only those pixels receive gradient."""
    index = torch.tensor(pixels, dtype=torch.long, device=q_rows.device).reshape(-1, 2)
    predicted = q_rows[torch.arange(q_rows.shape[0], device=q_rows.device), index[:, 0], index[:, 1]]
    return F.smooth_l1_loss(predicted, predicted.new_tensor(labels), reduction="sum"), predicted
