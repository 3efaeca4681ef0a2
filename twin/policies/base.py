"""What every policy returns, and the interface the runtime loop calls."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from twin.types import Heightmaps, Outcome, Primitive


@dataclass
class Decision:
    """A chosen primitive with the scores behind it (for the viewers and the transitions log)."""

    primitive: Primitive
    q_value: float
    q_maps: dict[str, np.ndarray] = field(default_factory=dict)  # kind -> (R, H, W) scores
    masks: dict[str, np.ndarray] = field(default_factory=dict)  # kind -> (H, W) bool
    # kind -> (R, H, W): the scores the policy chose among (q_maps with what it rules out at -inf);
    # a learner takes the next state's best value from them
    value_maps: dict[str, np.ndarray] = field(default_factory=dict)
    explored: bool = False  # True when exploration, not the argmax, chose it
    epsilon: float = 0.0


class Policy(Protocol):
    def decide(self, heightmaps: Heightmaps) -> Decision:
        """Choose the next primitive from the current heightmaps."""
        ...

    def observe_outcome(self, decision: Decision, outcome: Outcome, next_heightmaps: Heightmaps,
                        terminal: bool = False) -> None:
        """Told after each action, `terminal` when it ended the episode (learning policies train
        here; others may ignore it)."""
        ...
