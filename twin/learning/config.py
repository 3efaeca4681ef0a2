"""The learning configuration. The defaults are the paper's (VPG's) settings; every improvement is an
option that is off by default, so the paper's configuration is always reproducible."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from twin.errors import ConfigError
from twin.learning.device import PRECISIONS
from twin.learning.network import BACKBONES, BORDERS, NUM_ROTATIONS, PushGraspNet

MASKS = ("none", "binary", "centre", "centre-on-object")
OPTIMISERS = ("sgd", "adam")
REPLAY_RULES = ("vpg", "balanced")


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
    replay: bool = True  # prioritised replay after each executed action
    replay_batch: int = 1  # replayed transitions per optimiser step (VPG: 1)
    replay_updates: int = 1  # optimiser steps on replayed minibatches per executed action (VPG: 1)
    replay_rule: str = "vpg"  # vpg: same primitive, opposite outcome; balanced: every (primitive, outcome)
    augment: bool = False  # improvement: each replayed sample seen under a random symmetry of the square
    border: str = "zeros"  # what the trunk sees past the map: zeros (VPG) or the table's colour
    recompute_replay_labels: bool = False  # improvement: relabel replayed samples with the current net
    clear_jaws: bool = False  # improvement: grasp only at rotations whose open jaws land on nothing
    avoid_repeats: bool = False  # improvement: no failed action again on an unchanged scene (training too)
    max_pushes: int = 0  # improvement: after this many pushes in a row the next action is a grasp (0: never)
    lost_object_fails: bool = False  # improvement: no reward for an action after which an object left
    keep_in: bool = False  # improvement: no push whose reach leaves the workspace (training too)
    bound_target: bool = False  # improvement: max Q(s') clipped to what any future can be worth
    # VPG's own loop: every action is learned after the next decision, while the next action runs (so
    # the learner never holds the arm up); off, an action without a future is learned before it
    learn_while_acting: bool = False
    precision: str = "auto"

    def __post_init__(self) -> None:
        checks = [("backbone", BACKBONES), ("mask", MASKS), ("optimiser", OPTIMISERS),
                  ("precision", PRECISIONS), ("replay_rule", REPLAY_RULES), ("border", BORDERS)]
        for name, allowed in checks:
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} {getattr(self, name)!r}: expected one of {list(allowed)}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ConfigError(f"epsilon {self.epsilon}: expected a probability in [0, 1]")
        for name in ("lr", "weight_decay", "momentum"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{name} {value}: expected a finite number >= 0")
        if not (math.isfinite(self.gamma) and 0.0 <= self.gamma < 1.0):
            raise ConfigError(f"gamma {self.gamma}: expected a discount in [0, 1)")
        if not (0.0 < self.epsilon_decay <= 1.0 and 0.0 <= self.epsilon_min <= 1.0):
            raise ConfigError(f"epsilon_decay {self.epsilon_decay} / epsilon_min {self.epsilon_min}: "
                              "expected a decay in (0, 1] and a probability")
        if not 0 <= self.max_pushes <= 100:
            raise ConfigError(f"max_pushes {self.max_pushes}: expected 0 (no limit) .. 100")
        for name in ("replay_batch", "replay_updates"):
            if not 1 <= getattr(self, name) <= 256:
                raise ConfigError(f"{name} {getattr(self, name)}: expected 1..256")
        if self.num_rotations % 4 or self.num_rotations <= 0:
            raise ConfigError(f"num_rotations {self.num_rotations}: expected a positive multiple of 4")

    def make_network(self) -> PushGraspNet:
        """A freshly initialised network of this configuration (seed torch first)."""
        return PushGraspNet(self.backbone, self.num_rotations, border=self.border)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> LearningConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"learning config has unknown key {unknown[0]!r}")
        return cls(**values)


# Named configurations: `paper` is the paper's (VPG's) settings, `twin` the best one measured here
# (docs/learning.md has the ablation behind it). `twin train` starts from `twin` unless told.
PRESETS: dict[str, LearningConfig] = {
    "paper": LearningConfig(),
    "twin": LearningConfig(optimiser="adam", lr=1e-3, replay_batch=8, replay_updates=2,
                           replay_rule="balanced", augment=True, border="table", epsilon_decay=0.9998,
                           avoid_repeats=True, max_pushes=3),
}


def preset(name: str, **overrides: Any) -> LearningConfig:
    """A preset with some values replaced (each override is range-checked like any config)."""
    if name not in PRESETS:
        raise ConfigError(f"preset {name!r}: expected one of {sorted(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides)
