"""The learning curve: grasp success over the last 200 grasp attempts against training steps, the
"steps to 80 %" figure (the first step at which a full window reaches the threshold), and its PNG."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from twin.atomic import atomic_path

WINDOW = 200
THRESHOLD = 0.8


def rolling_grasp_success(grasp_steps: Sequence[int], successes: Sequence[bool],
                          window: int = WINDOW) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per grasp attempt: (step, rate over the last min(window, n) attempts, attempts in the window)."""
    outcomes = np.asarray(successes, dtype=float)
    cumulative = np.concatenate([[0.0], np.cumsum(outcomes)])
    ends = np.arange(1, len(outcomes) + 1)
    starts = np.maximum(0, ends - window)
    counts = ends - starts
    rates = (cumulative[ends] - cumulative[starts]) / np.maximum(counts, 1)
    return np.asarray(grasp_steps, dtype=int), rates, counts


def steps_to_threshold(grasp_steps: Sequence[int], successes: Sequence[bool], threshold: float = THRESHOLD,
                       window: int = WINDOW) -> int | None:
    """First training step (1-based count of steps taken) at which the last `window` grasp attempts
    succeeded at >= threshold; None if never."""
    steps, rates, counts = rolling_grasp_success(grasp_steps, successes, window)
    reached = np.nonzero((counts >= window) & (rates >= threshold - 1e-12))[0]
    return int(steps[reached[0]]) + 1 if reached.size else None


def save_learning_curve(path: Path, curves: dict[str, tuple[Sequence[int], Sequence[bool]]],
                        title: str, window: int = WINDOW) -> None:
    """One line per label (e.g. a mask or a seed); written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 4), dpi=100)
    for label, (grasp_steps, successes) in curves.items():
        steps, rates, _ = rolling_grasp_success(grasp_steps, successes, window)
        axes.plot(steps + 1, rates, label=label)
    axes.axhline(THRESHOLD, color="grey", linestyle="--", linewidth=0.8)
    axes.set_xlabel("training step")
    axes.set_ylabel(f"grasp success (last {window} attempts)")
    axes.set_ylim(0, 1)
    axes.set_title(title)
    if curves:
        axes.legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            figure.savefig(tmp, format="png")
    finally:
        plt.close(figure)
