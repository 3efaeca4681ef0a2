"""Transitions and VPG's prioritised replay.

VPG's rule (`sample`): after each training step one extra transition is replayed, drawn from past
transitions of the same primitive with the opposite outcome, ranked by surprise |predicted - label|
and picked with a power-law bias towards the most surprising (numpy's power(2) distribution over the
ascending rank). `sample_balanced` draws a minibatch: each sample from a (primitive, outcome) group
chosen at random, ranked the same way within it, so rare outcomes (early successes) are seen as
often as common ones.
The heightmaps live in an ObservationStore; the buffer holds only small records, so it goes into
every checkpoint whole.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass
class Transition:
    step: int
    kind: str
    pixel: tuple[int, int]
    rotation: int
    reward: float
    success: bool
    terminal: bool
    state_id: int
    next_id: int
    predicted: float  # Q at the executed action when last evaluated
    label: float | None = None

    @property
    def surprise(self) -> float:
        return abs(self.predicted - self.label) if self.label is not None else 0.0


class PrioritisedReplay:
    def __init__(self) -> None:
        self.transitions: list[Transition] = []

    def __len__(self) -> int:
        return len(self.transitions)

    def add(self, transition: Transition) -> None:
        self.transitions.append(transition)

    def sample(self, kind: str, success: bool, rng: np.random.Generator) -> Transition | None:
        """A past labelled `kind` transition whose outcome differs from `success`, or None."""
        candidates = [t for t in self.transitions
                      if t.kind == kind and t.success != success and t.label is not None]
        if not candidates:
            return None
        return _draw_by_surprise(candidates, rng)

    def sample_balanced(self, size: int, rng: np.random.Generator) -> list[Transition]:
        """`size` labelled transitions, each from a random (primitive, outcome) group (may repeat)."""
        groups: dict[tuple[str, bool], list[Transition]] = {}
        for t in self.transitions:
            if t.label is not None:
                groups.setdefault((t.kind, t.success), []).append(t)
        if not groups:
            return []
        keys = sorted(groups)
        ranked = {key: sorted(groups[key], key=lambda t: (t.surprise, t.step)) for key in keys}
        return [_pick_ranked(ranked[keys[int(rng.integers(len(keys)))]], rng) for _ in range(size)]

    @staticmethod
    def row(transition: Transition) -> dict:
        return dataclasses.asdict(transition)

    @staticmethod
    def from_row(row: dict) -> Transition:
        return Transition(**{**row, "pixel": tuple(row["pixel"])})

    def state_dict(self) -> list[dict]:
        return [self.row(t) for t in self.transitions]

    def load_state_dict(self, rows: list[dict]) -> None:
        self.transitions = [self.from_row(row) for row in rows]


def _draw_by_surprise(candidates: list[Transition], rng: np.random.Generator) -> Transition:
    return _pick_ranked(sorted(candidates, key=lambda t: (t.surprise, t.step)), rng)


def _pick_ranked(ranked: list[Transition], rng: np.random.Generator) -> Transition:
    """Power-law bias towards the end of the ascending ranking (VPG: numpy's power(2))."""
    return ranked[int(np.round(rng.power(2) * (len(ranked) - 1)))]
