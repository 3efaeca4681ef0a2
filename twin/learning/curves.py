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


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_rolling(axes, grasp_steps: Sequence[int], successes: Sequence[bool], window: int, **style) -> None:
    steps, rates, _ = rolling_grasp_success(grasp_steps, successes, window)
    axes.plot(steps + 1, rates, **style)


def _frame_axes(axes, window: int, ylabel: bool = True) -> None:
    axes.axhline(THRESHOLD, color="grey", linestyle="--", linewidth=0.8)
    axes.set_xlabel("training step")
    if ylabel:
        axes.set_ylabel(f"grasp success (last {window} attempts)")
    axes.set_ylim(0, 1)


def _save_figure(plt, figure, path: Path) -> None:
    try:
        with atomic_path(path, suffix=".png") as tmp:
            figure.savefig(tmp, format="png")
    finally:
        plt.close(figure)


def save_learning_curve(path: Path, curves: dict[str, tuple[Sequence[int], Sequence[bool]]],
                        title: str, window: int = WINDOW) -> None:
    """One line per label (e.g. a mask or a seed); written atomically."""
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7, 4), dpi=100)
    for label, (grasp_steps, successes) in curves.items():
        _draw_rolling(axes, grasp_steps, successes, window, label=label)
    _frame_axes(axes, window)
    axes.set_title(title)
    if curves:
        axes.legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    _save_figure(plt, figure, path)


Run = tuple[Sequence[int], Sequence[bool]]  # (grasp_steps, successes)


def save_curves_by_group(path: Path, curves: dict[tuple[str, str], list[Run]], title: str,
                         window: int = WINDOW, styles: dict[str, dict] | None = None) -> None:
    """One panel per group, one colour per label, a thin line per run: curves[(label, panel)] is a
    list of (grasp_steps, successes), e.g. one per seed, drawn in the panel titled `panel`. One
    legend entry per label, not per run; styles[label] adds or replaces matplotlib line options (e.g.
    dashed for learning switched off, the colour of the configuration it is the baseline of)."""
    styles = styles or {}
    plt = _pyplot()
    panels, labels = sorted({panel for _, panel in curves}), sorted({label for label, _ in curves})
    lines = {label: {"color": f"C{i % 10}", **styles.get(label, {})} for i, label in enumerate(labels)}
    figure, axes = plt.subplots(1, len(panels), figsize=(max(7.0, 4 * len(panels)), 3.6 + 0.2 * len(labels)),
                                dpi=100, sharey=True, squeeze=False)
    for column, (ax, panel) in enumerate(zip(axes[0], panels, strict=True)):
        for (label, drawn_in), runs in sorted(curves.items()):
            if drawn_in == panel:
                for grasp_steps, successes in runs:
                    _draw_rolling(ax, grasp_steps, successes, window, linewidth=0.9, alpha=0.8,
                                  **lines[label])
        _frame_axes(ax, window, ylabel=column == 0)
        ax.set_title(panel)
    figure.legend(handles=[plt.Line2D([], [], label=label, **lines[label]) for label in labels],
                  loc="lower center", ncol=1, fontsize=8)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout(rect=(0, 0.2 * len(labels) / (3.6 + 0.2 * len(labels)), 1, 1))
    _save_figure(plt, figure, path)
