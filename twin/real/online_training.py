"""`twin run --mode real --train`: keep training the sim-trained policy on the real cell (the paper's
sim-to-real step).

The learned policy gets a Learner (labels, Huber loss at the executed pixel, prioritised replay, as in
`twin train`) and, after every action, the model, optimiser and replay are checkpointed atomically
into the run folder, so a crash costs at most the action in flight. A real scene cannot be replayed,
so a stopped run continues from its checkpoint as a new run (`--checkpoint RUN/checkpoint.pt`).
"""

from __future__ import annotations

import json
import time
from contextlib import AbstractContextManager
from pathlib import Path

from twin.errors import ConfigError
from twin.learning.transitions_log import TRANSITIONS, transition_row
from twin.policies.base import Decision
from twin.types import Heightmaps, Outcome

CHECKPOINT = "checkpoint.pt"


class OnlineTraining:
    """The run's learner on the real cell: labels and trains like `twin train`'s, then logs the action
    in the same schema and checkpoints into `run_dir` (the Runner calls it at the same two points)."""

    def __init__(self, policy, run_dir: Path, workspace) -> None:
        from twin.learning.learner import Learner
        from twin.learning.observations import ObservationStore

        if not hasattr(policy, "net"):
            raise ConfigError("--train needs --policy learned: only the Q-network learns")
        self.run_dir = Path(run_dir)
        if (self.run_dir / CHECKPOINT).exists():
            raise ConfigError(f"{self.run_dir} already holds a run; choose another --out")
        self.policy = policy
        self.learner = Learner(policy, ObservationStore(self.run_dir / "observations", workspace))
        self.steps = 0
        self.episode = 0
        self._started = time.perf_counter()

    def learning_meanwhile(self, decision: Decision) -> AbstractContextManager[None]:
        """The previous action labelled and learned from while the arm executes `decision`."""
        self._started = time.perf_counter()
        return self.learner.learning_meanwhile(decision)

    def record(self, state: Heightmaps, decision: Decision, outcome: Outcome, next_state: Heightmaps,
               terminal: bool) -> None:
        from twin.learning.checkpoint import capture_rng_states, save_checkpoint

        transition = self.learner.record(state, decision, outcome, next_state, terminal)
        row = transition_row(self.steps, self.episode, transition, outcome, q=decision.q_value,
                             explored=decision.explored, epsilon=decision.epsilon,
                             loss=self.learner.last_loss,
                             grasp_success_rolling=None, done=terminal, done_reason="",
                             wall_s=time.perf_counter() - self._started)
        with open(self.run_dir / TRANSITIONS, "a") as log:
            log.write(json.dumps(row) + "\n")
        self.steps += 1
        self.episode += bool(terminal)
        save_checkpoint(self.run_dir / CHECKPOINT, {
            "model": self.policy.net.state_dict(),
            "config": self.policy.config.to_dict(),
            "learner": self.learner.state_dict(),
            "state": {"step": self.steps, "mode": "real"},
            "rng": capture_rng_states(self.policy.rng),
        })
