"""`twin run --mode real --train`: keep training the sim-trained policy on the real cell (the paper's
sim-to-real step).

The learned policy gets a Learner (labels, Huber loss at the executed pixel, prioritised replay, as in
`twin train`) and, after every action, the model, optimiser and replay are checkpointed atomically
into the run folder, so a crash costs at most the action in flight. A real scene cannot be replayed,
so a stopped run continues from its checkpoint as a new run (`--checkpoint RUN/checkpoint.pt`).
"""

from __future__ import annotations

import json
from pathlib import Path

from twin.errors import ConfigError

CHECKPOINT = "checkpoint.pt"
TRANSITIONS = "transitions.jsonl"


class OnlineTraining:
    """A Learner for `policy` (the run's loop feeds it) checkpointed into `run_dir` after each action."""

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

    def after_action(self, episode: int, outcome) -> None:
        """Log the action and checkpoint: called once per action, after the learner saw it."""
        from twin.learning.checkpoint import capture_rng_states, save_checkpoint

        primitive = outcome.primitive
        row = {"step": self.steps, "episode": episode, "kind": primitive.kind, "pixel": primitive.pixel,
               "rotation": primitive.rotation, "reward": outcome.reward, "success": bool(outcome.success),
               "refused": bool(outcome.refused), "reason": outcome.reason, "loss": self.learner.last_loss}
        with open(self.run_dir / TRANSITIONS, "a") as log:
            log.write(json.dumps(row) + "\n")
        self.steps += 1
        save_checkpoint(self.run_dir / CHECKPOINT, {
            "model": self.policy.net.state_dict(),
            "config": self.policy.config.to_dict(),
            "learner": self.learner.state_dict(),
            "state": {"step": self.steps, "mode": "real"},
            "rng": capture_rng_states(self.policy.rng),
        })
