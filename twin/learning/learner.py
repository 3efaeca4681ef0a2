"""The Q-learning update: label each executed action, backpropagate the Huber loss at its pixel and
rotation(s) only, then replay one prioritised sample.

VPG's order is kept so a step needs a single 16-rotation forward pass: the label of an action whose
outcome has a future, r + gamma * max Q(s'), is computed from the forward pass that the next
decision makes on s' anyway (`finish_pending`); actions without a future are trained at once.
"""

from __future__ import annotations

import numpy as np
import torch

from twin.learning.agent import LearnedPolicy, action_masks, heightmaps_to_tensors
from twin.learning.config import LearningConfig
from twin.learning.device import autocast
from twin.learning.labels import executed_rotations, has_future, masked_max, pixel_loss, target_value
from twin.learning.observations import ObservationStore
from twin.learning.replay import PrioritisedReplay, Transition
from twin.policies.base import Decision
from twin.types import Heightmaps, Outcome


def make_optimiser(net: torch.nn.Module, config: LearningConfig) -> torch.optim.Optimizer:
    if config.optimiser == "adam":
        return torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.SGD(net.parameters(), lr=config.lr, momentum=config.momentum,
                           weight_decay=config.weight_decay)


class Learner:
    def __init__(self, policy: LearnedPolicy, store: ObservationStore) -> None:
        self.policy = policy
        self.config = policy.config
        self.net = policy.net
        self.store = store
        self.optimiser = make_optimiser(self.net, self.config)
        self.replay = PrioritisedReplay()
        self.pending: Transition | None = None
        self.next_obs_id = 0
        self.updates = 0
        self.recorded = 0
        self.last_loss: float | None = None
        self._last_next: tuple[Heightmaps, int] | None = None
        policy.learner = self

    # -- recording -------------------------------------------------------------------------------
    def _obs_id(self, heightmaps: Heightmaps) -> int:
        if self._last_next is not None and self._last_next[0] is heightmaps:
            return self._last_next[1]
        obs_id = self.next_obs_id
        self.next_obs_id += 1
        self.store.put(obs_id, heightmaps)
        return obs_id

    def record(self, state: Heightmaps, decision: Decision, outcome: Outcome, next_state: Heightmaps,
               terminal: bool) -> Transition:
        """Store the executed action; train on it now unless its label waits for Q(s')."""
        primitive = decision.primitive
        state_id = self._obs_id(state)
        next_id = self._obs_id(next_state)
        self._last_next = (next_state, next_id)
        transition = Transition(
            step=self.recorded, kind=primitive.kind,
            pixel=tuple(primitive.pixel), rotation=int(primitive.rotation), reward=float(outcome.reward),
            success=bool(outcome.success), terminal=bool(terminal), state_id=state_id, next_id=next_id,
            predicted=float(decision.q_value))
        self.recorded += 1
        if has_future(transition.success, transition.terminal):
            self.pending = transition
        else:
            transition.label = target_value(transition.reward, self.config.gamma, None)
            self._learn(transition)
        return transition

    def finish_pending(self, next_q_maps: dict[str, np.ndarray], next_masks: dict[str, np.ndarray]) -> None:
        if self.pending is None:
            return
        transition, self.pending = self.pending, None
        transition.label = target_value(transition.reward, self.config.gamma,
                                        masked_max(next_q_maps, next_masks))
        self._learn(transition)

    # -- updates ---------------------------------------------------------------------------------
    def _learn(self, transition: Transition) -> None:
        self.last_loss = self.backprop(transition, transition.label)
        self.replay.add(transition)
        if self.config.replay:
            sample = self.replay.sample(transition.kind, transition.success, self.policy.rng)
            if sample is not None:
                label = self._relabel(sample) if self.config.recompute_replay_labels else sample.label
                self.backprop(sample, label)
        self.updates += 1
        if self.config.epsilon_decay < 1.0:
            decayed = self.policy.epsilon * self.config.epsilon_decay
            self.policy.epsilon = max(self.config.epsilon_min, decayed)

    def _relabel(self, sample: Transition) -> float:
        if not has_future(sample.success, sample.terminal):
            return sample.label
        next_state = self.store.get(sample.next_id)
        future = masked_max(self.policy.q_maps(next_state), action_masks(next_state, self.config.mask))
        sample.label = target_value(sample.reward, self.config.gamma, future)
        return sample.label

    def backprop(self, transition: Transition, label: float) -> float:
        """One SGD step on the Huber loss at the executed pixel and rotation(s); returns the loss and
        refreshes the transition's predicted Q (its surprise for the replay ranking)."""
        state = self.store.get(transition.state_id)
        color, depth = heightmaps_to_tensors(state, self.policy.device)
        rotations = executed_rotations(transition.kind, transition.rotation, self.config.num_rotations)
        self.net.train()
        with autocast(self.policy.device, self.config.precision):
            q = self.net.nets[transition.kind](color, depth, rotations)[0]
        loss = pixel_loss(q.float(), transition.pixel, label)
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.optimiser.step()
        transition.predicted = float(q[0, transition.pixel[0], transition.pixel[1]].detach())
        return float(loss.detach())

    # -- checkpointing ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "optimiser": self.optimiser.state_dict(),
            "replay": self.replay.state_dict(),
            "pending": None if self.pending is None else PrioritisedReplay.row(self.pending),
            "next_obs_id": self.next_obs_id,
            "last_next_id": None if self._last_next is None else self._last_next[1],
            "updates": self.updates,
            "recorded": self.recorded,
            "epsilon": self.policy.epsilon,
        }

    def load_state_dict(self, state: dict) -> None:
        self.optimiser.load_state_dict(state["optimiser"])
        self.replay.load_state_dict(state["replay"])
        self.pending = None if state["pending"] is None else PrioritisedReplay.from_row(state["pending"])
        self.next_obs_id = state["next_obs_id"]
        self.updates = state["updates"]
        self.recorded = state["recorded"]
        self.policy.epsilon = state["epsilon"]
        self._last_next = None

    def adopt_next_observation(self, heightmaps: Heightmaps, obs_id: int) -> None:
        """After a resume: the current observation is the stored one with this id (no re-write)."""
        self._last_next = (heightmaps, obs_id)
