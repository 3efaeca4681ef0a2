"""The twin's own policies (twin.policies: heuristic, learned) acting through the Gymnasium API, so
that they run in the same loop, and are scored the same way, as a third-party agent."""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.gym.env import action_from_primitive
from twin.policies.base import Decision, Policy
from twin.types import Heightmaps, Outcome, Workspace


class PolicyAgent:
    """act(observation) -> action; observe(...) tells the policy what its action did (the heuristic
    remembers failed pushes, the learned policy learns when a Learner is attached)."""

    def __init__(self, policy: Policy, workspace: Workspace) -> None:
        self.policy = policy
        self.workspace = workspace
        self._decision: Decision | None = None

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        self._decision = self.policy.decide(self._heightmaps(observation))
        return action_from_primitive(self._decision.primitive)

    def observe(self, reward: float, next_observation: dict[str, np.ndarray], terminated: bool,
                truncated: bool, info: dict[str, Any]) -> None:
        """After env.step(act(...)): the outcome as the policy would see it from CellEnv."""
        if self._decision is None:
            raise RuntimeError("observe() before act(): expected one act() per env.step()")
        outcome = Outcome(self._decision.primitive, success=info["success"], reward=reward,
                          refused=info["refused"], reason=info["reason"])
        self.policy.observe_outcome(self._decision, outcome, self._heightmaps(next_observation),
                                    terminal=terminated or truncated)
        self._decision = None

    def _heightmaps(self, observation: dict[str, np.ndarray]) -> Heightmaps:
        return Heightmaps(color=observation["color"], depth=observation["depth"], workspace=self.workspace)
