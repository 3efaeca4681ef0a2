"""What a viewer's panel shows, folded from the event stream: step, episode, the last decision and
outcome, rolling grasp success and actions per second. Pure bookkeeping, no drawing, so both
viewers and their tests share one definition."""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

from twin.events import DecisionEvent, EpisodeEvent, Event, ObservationEvent, OutcomeEvent
from twin.types import Outcome, Primitive

ROLLING_WINDOW = 20  # grasp attempts in the rolling success rate when the loop does not send one
RATE_WINDOW = 10  # outcomes over which actions per second are measured


@dataclass
class RunState:
    step: int = 0
    episode: int = 0
    primitive: Primitive | None = None
    q_value: float | None = None
    epsilon: float | None = None
    explored: bool = False
    outcome: Outcome | None = None
    rolling_grasp_success: float | None = None
    loss: float | None = None
    episodes_done: int = 0
    _grasps: deque = field(default_factory=lambda: deque(maxlen=ROLLING_WINDOW))
    _outcome_times: deque = field(default_factory=lambda: deque(maxlen=RATE_WINDOW))

    def update(self, event: Event, now: float | None = None) -> None:
        """Fold one event in; `now` (seconds, monotonic) is for tests."""
        if isinstance(event, ObservationEvent):
            self.step, self.episode = event.step, event.episode
        elif isinstance(event, DecisionEvent):
            self.step, self.episode = event.step, event.episode
            self.primitive, self.q_value = event.primitive, event.q_value
            self.epsilon, self.explored = event.epsilon, event.explored
            self.outcome = None
        elif isinstance(event, OutcomeEvent):
            self.step, self.episode = event.step, event.episode
            self.outcome = event.outcome
            self.loss = event.loss if event.loss is not None else self.loss
            if event.outcome.primitive.kind == "grasp" and not event.outcome.refused:
                self._grasps.append(bool(event.outcome.success))
            if event.rolling_grasp_success is not None:
                self.rolling_grasp_success = event.rolling_grasp_success
            elif self._grasps:
                self.rolling_grasp_success = sum(self._grasps) / len(self._grasps)
            self._outcome_times.append(time.monotonic() if now is None else now)
        elif isinstance(event, EpisodeEvent):
            self.episodes_done += 1

    @property
    def actions_per_second(self) -> float | None:
        """Outcomes per wall-clock second over the last few actions (None before two)."""
        if len(self._outcome_times) < 2:
            return None
        span = self._outcome_times[-1] - self._outcome_times[0]
        return (len(self._outcome_times) - 1) / span if span > 0 else None

    def panel_lines(self) -> dict[str, str]:
        """Label -> text for the panel (dashes for what is not known yet)."""

        def fmt(value: float | None, spec: str) -> str:
            return "–" if value is None else format(value, spec)

        primitive = "–"
        if self.primitive is not None:
            p = self.primitive
            primitive = f"{p.kind} at ({p.position[0]:+.3f}, {p.position[1]:+.3f}) m"
            if p.rotation is not None:
                primitive += f", rot {p.rotation}"
            if self.explored:
                primitive += " (explore)"
        outcome = "–"
        if self.outcome is not None:
            o = self.outcome
            verdict = "refused" if o.refused else ("success" if o.success else "failure")
            outcome = f"{o.primitive.kind} {verdict}, reward {o.reward:g}"
        rolling = self.rolling_grasp_success
        return {
            "step": str(self.step),
            "episode": str(self.episode),
            "primitive": primitive,
            "Q value": fmt(self.q_value, ".3f"),
            "outcome": outcome,
            "grasp success": "–" if rolling is None else f"{100 * rolling:.0f} %",
            "epsilon": fmt(self.epsilon, ".3f"),
            "actions/s": fmt(self.actions_per_second, ".2f"),
        }
