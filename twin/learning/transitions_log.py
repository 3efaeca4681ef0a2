"""transitions.jsonl: one row per executed action, the same schema for `twin train` and for
`twin run --mode real --train` (so `twin export` and any other reader see one kind of log).

Each row names the stored heightmaps the action was chosen from and led to (`state_id`, `next_id`
in the run's observations/ folder), so a reader needs no checkpoint to pair them.
"""

from __future__ import annotations

from typing import Any

from twin.learning.replay import Transition
from twin.types import Outcome

TRANSITIONS = "transitions.jsonl"


def transition_row(step: int, episode: int, transition: Transition, outcome: Outcome, *, q: float,
                   explored: bool, epsilon: float, loss: float | None, grasp_success_rolling: float | None,
                   done: bool, done_reason: str, wall_s: float) -> dict[str, Any]:
    """The row of one action; `q` is the value it was chosen with, `transition` its learner record."""
    primitive = outcome.primitive
    return {
        "step": step, "episode": episode, "kind": primitive.kind,
        "row": primitive.pixel[0], "col": primitive.pixel[1], "rotation": primitive.rotation,
        "angle": round(primitive.angle, 6), "position": [round(v, 5) for v in primitive.position],
        "q": q, "reward": outcome.reward, "success": bool(outcome.success),
        "refused": bool(outcome.refused), "reason": outcome.reason, "explored": explored, "epsilon": epsilon,
        "loss": loss, "grasp_success_rolling": grasp_success_rolling, "done": bool(done),
        "done_reason": done_reason or "", "state_id": transition.state_id, "next_id": transition.next_id,
        "wall_s": round(wall_s, 4),
    }
