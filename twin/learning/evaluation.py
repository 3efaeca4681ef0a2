"""Test trials of a policy on scenarios, scored with twin.metrics (VPG's definitions).

A trial ends when the env says so (workspace empty, 10 consecutive failed actions, an object left
the workspace) or, as a guard VPG does not have, after `max_actions` actions (default
twin.metrics.action_limit; the trial is then incomplete).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.metrics import Summary, TrialRecord, summarize


@dataclass
class ScenarioResult:
    scenario: str
    summary: Summary
    trials: list[TrialRecord]
    wall_s: float

    def as_dict(self) -> dict:
        return {"scenario": self.scenario, **self.summary.as_dict(), "wall_s": round(self.wall_s, 2),
                "per_trial": [{"completed": t.completed, "actions": t.actions, "grasps": t.grasps,
                               "successful_grasps": t.successful_grasps, "reason": t.reason}
                              for t in self.trials]}


def trial_seed(seed: int, scenario: str, trial: int) -> int:
    key = [seed, trial, *scenario.encode()]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def evaluate(env: Any, policy: Any, scenario: str, trials: int, seed: int, max_actions: int | None,
             progress: bool = True, learner: Any = None) -> ScenarioResult:
    """The policy greedy over `trials` seeded trials; with a learner, it keeps learning meanwhile."""
    from tqdm import tqdm

    from twin.runtime import Runner

    started = time.perf_counter()
    runner = Runner(env, policy, max_actions=max_actions, learner=learner)  # `twin run`'s, no viewers
    records = []
    bar = tqdm(range(trials), desc=f"eval {scenario}", unit="trial", disable=not progress)
    for trial in bar:
        records.append(runner.run_episode(scenario, trial_seed(seed, scenario, trial), trial))
        summary = summarize(records)
        bar.set_postfix(done=f"{summary.completion:.0%}", grasp=f"{summary.grasp_success:.0%}")
    return ScenarioResult(scenario, summarize(records), records, time.perf_counter() - started)


@dataclass(frozen=True)
class EvalJob:
    """One scenario's trials of one checkpoint: a unit a sweep can run anywhere (a Ray task or here),
    building its own policy and cell from these settings so its figures do not depend on where it
    ran or what ran before it."""

    scenario: str
    trials: int
    seed: int
    checkpoint: Path | None = None  # None: the shipped model
    mask: str | None = None
    epsilon: float = 0.0
    max_actions: int | None = None
    cell: str | None = None
    camera_noise: bool = True
    progress: bool = False


def evaluate_job(job: EvalJob) -> ScenarioResult:
    """evaluate() on a fresh greedy policy (load_policy's guards) and a fresh simulated cell."""
    from twin.learning.agent import load_policy
    from twin.learning.simenv import SimTrainingEnv

    policy = load_policy(job.checkpoint, mask=job.mask, epsilon=job.epsilon, seed=job.seed)
    env = SimTrainingEnv(job.cell, job.seed, camera_noise=job.camera_noise)
    return evaluate(env, policy, job.scenario, job.trials, job.seed, job.max_actions, progress=job.progress)
