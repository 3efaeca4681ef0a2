"""Test-trial metrics exactly as VPG computes them (see method-and-baselines.md and VPG's evaluate.py).

A trial starts with N objects and ends when the workspace is empty, after 10 consecutive failed
actions, or when an object leaves the workspace (then it is incomplete).
- completion: share of all trials that removed every object;
- grasp success: successful grasps / grasp attempts of a trial, averaged over trials;
- action efficiency: N objects / all actions of a trial, averaged over trials (1.0 = one grasp per
  object).
VPG's evaluate.py averages grasp success and action efficiency over the *completed* trials only
(`valid_clearance`), which keeps action efficiency within 0..1 unless one grasp lifts two objects
(it happens in packed arrangements). We do the same. When no trial
completed, grasp success falls back to the mean over all trials that attempted a grasp (so a run
that never clears the table still reports how well it grasps) and action efficiency is 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from twin.types import Outcome

ACTION_LIMIT_REASON = "action limit"


def action_limit(n_objects: int) -> int:
    """Actions after which a test trial that neither cleared nor failed 10 in a row ends, incomplete
    (a guard VPG does not have: a greedy policy can shuffle objects for ever): 3 per object + 10."""
    return 3 * max(1, n_objects) + 10


@dataclass
class TrialRecord:
    """What one test trial did, counted action by action."""

    n_objects: int
    actions: int = 0
    grasps: int = 0
    successful_grasps: int = 0
    pushes: int = 0
    successful_pushes: int = 0
    refused: int = 0
    completed: bool = False
    reason: str = ""
    sim_s: float = 0.0

    def add(self, outcome: Outcome) -> None:
        """Count one executed (or refused) action."""
        self.actions += 1
        self.sim_s += outcome.sim_time
        if outcome.refused:
            self.refused += 1
        if outcome.primitive.kind == "grasp":
            self.grasps += 1
            self.successful_grasps += int(outcome.success)
        else:
            self.pushes += 1
            self.successful_pushes += int(outcome.success)

    @property
    def grasp_success(self) -> float | None:
        """Successful grasps / grasp attempts; None when the trial attempted no grasp."""
        return self.successful_grasps / self.grasps if self.grasps else None

    @property
    def action_efficiency(self) -> float | None:
        """N objects / actions taken; None for a trial without actions."""
        return self.n_objects / self.actions if self.actions else None


@dataclass
class Summary:
    """Aggregate over trials: means (fractions 0..1), their standard deviations, and totals."""

    trials: int
    completed_trials: int
    completion: float
    grasp_success: float
    grasp_success_std: float
    action_efficiency: float
    action_efficiency_std: float
    actions: int
    grasps: int
    successful_grasps: int
    pushes: int
    refused: int
    sim_s: float

    def as_dict(self) -> dict:
        return asdict(self)


def _mean_std(values: list[float]) -> tuple[float, float]:
    if not values:
        return 0.0, 0.0
    array = np.asarray(values, dtype=float)
    return float(array.mean()), float(array.std())


def summarize(trials: list[TrialRecord]) -> Summary:
    """The VPG aggregation: completion over all trials, the rest over completed trials."""
    completed = [t for t in trials if t.completed]
    pool = completed if completed else trials
    grasp_rates = [t.grasp_success for t in pool if t.grasp_success is not None]
    efficiencies = [t.action_efficiency for t in completed if t.action_efficiency is not None]
    grasp_mean, grasp_std = _mean_std(grasp_rates)
    efficiency_mean, efficiency_std = _mean_std(efficiencies)
    return Summary(
        trials=len(trials),
        completed_trials=len(completed),
        completion=len(completed) / len(trials) if trials else 0.0,
        grasp_success=grasp_mean,
        grasp_success_std=grasp_std,
        action_efficiency=efficiency_mean,
        action_efficiency_std=efficiency_std,
        actions=sum(t.actions for t in trials),
        grasps=sum(t.grasps for t in trials),
        successful_grasps=sum(t.successful_grasps for t in trials),
        pushes=sum(t.pushes for t in trials),
        refused=sum(t.refused for t in trials),
        sim_s=sum(t.sim_s for t in trials),
    )
