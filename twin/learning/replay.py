"""Transitions and VPG's prioritised replay.

After each training step one extra transition is replayed: drawn from past transitions of the same
primitive with the opposite outcome, ranked by surprise |predicted - label| and picked with a
power-law bias towards the most surprising (numpy's power(2) distribution over the ascending rank).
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
        ranked = sorted(candidates, key=lambda t: (t.surprise, t.step))
        index = int(np.round(rng.power(2) * (len(ranked) - 1)))
        return ranked[index]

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
