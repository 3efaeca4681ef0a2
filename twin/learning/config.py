"""The learning configuration. The defaults are the paper's (VPG's) settings; every improvement is an
option that is off by default, so the paper's configuration is always reproducible."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from twin.errors import ConfigError
from twin.learning.device import PRECISIONS
from twin.learning.network import BACKBONES, NUM_ROTATIONS

MASKS = ("none", "binary", "centre", "centre-on-object")
OPTIMISERS = ("sgd", "adam")


@dataclass(frozen=True)
class LearningConfig:
    backbone: str = "fast"
    mask: str = "centre"
    num_rotations: int = NUM_ROTATIONS
    gamma: float = 0.5
    optimiser: str = "sgd"
    lr: float = 1e-4
    momentum: float = 0.9
    weight_decay: float = 2e-5
    epsilon: float = 0.5  # probability of a random primitive type
    epsilon_decay: float = 1.0  # per training step (VPG's own code: 0.9998)
    epsilon_min: float = 0.1
    replay: bool = True  # one prioritised replay sample per step
    recompute_replay_labels: bool = False  # improvement: relabel replayed samples with the current net
    clear_jaws: bool = False  # improvement: grasp only at rotations whose open jaws land on nothing
    lost_object_fails: bool = False  # improvement: no reward for an action after which an object left
    precision: str = "auto"

    def __post_init__(self) -> None:
        checks = [("backbone", BACKBONES), ("mask", MASKS), ("optimiser", OPTIMISERS),
                  ("precision", PRECISIONS)]
        for name, allowed in checks:
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} {getattr(self, name)!r}: expected one of {list(allowed)}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ConfigError(f"epsilon {self.epsilon}: expected a probability in [0, 1]")
        if self.num_rotations % 4 or self.num_rotations <= 0:
            raise ConfigError(f"num_rotations {self.num_rotations}: expected a positive multiple of 4")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> LearningConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"learning config has unknown key {unknown[0]!r}")
        return cls(**values)
