"""The Q-learning update: label each executed action, backpropagate the Huber loss at its pixel and
rotation(s) only, then replay prioritised samples (VPG: one; the config may ask for minibatches,
several updates, a balanced draw and the square's symmetries).

VPG's order is kept so a step needs a single 16-rotation forward pass: the label of an action whose
outcome has a future, r + gamma * max Q(s'), is computed from the forward pass that the next
decision makes on s' anyway (`label_pending`, given that decision); actions without a future are
trained at once (`record`), or, with `learn_while_acting`, after the next decision too, as in VPG's
own loop. `learning_meanwhile` runs that labelling and its updates on the learner's own thread while
the caller executes the next action (on 2 cores the physics and the backprops then overlap; on the
real arm the learner never holds it up). The learner owns the optimiser and the replay, and moves
the policy's network and epsilon; the loop that owns both calls it (the policy never does).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import torch

from twin.env import GRASP_REWARD
from twin.learning.agent import LearnedPolicy, action_masks, heightmaps_to_tensors
from twin.learning.augment import Symmetry, random_symmetry
from twin.learning.config import LearningConfig
from twin.learning.device import autocast
from twin.learning.labels import (
    bounded,
    executed_rotations,
    has_future,
    huber_at_pixels,
    masked_max,
    target_value,
)
from twin.learning.network import PRIMITIVES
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
        # cell -> (pending, last next observation) when several cells feed this learner (`stream`)
        self._streams: dict[int, tuple[Transition | None, tuple[Heightmaps, int] | None]] = {}
        self._stream_ids: dict[int, int] = {}
        self._thread: ThreadPoolExecutor | None = None  # started by the first `learning_meanwhile`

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
        if self.config.learn_while_acting or has_future(transition.success, transition.terminal):
            self.pending = transition
        else:
            transition.label = target_value(transition.reward, self.config.gamma, None)
            self.learn(transition)
        return transition

    def label_pending(self, next_decision: Decision) -> None:
        """Label the previous action with the best value of the decision just made on its outcome's
        state (if it has a future), then train on it (nothing when no action waits)."""
        if self.pending is None:
            return
        future = has_future(self.pending.success, self.pending.terminal)
        self.label_pending_with(masked_max(next_decision.value_maps, next_decision.masks) if future else 0.0)

    def label_pending_with(self, future: float) -> None:
        """Label the previous action with `future`, max Q(s') as the cell that acted on s' computed it
        (`twin train --actors`: the cell's decision, not this process, made that forward pass);
        `future` is not used for an action without a future."""
        if self.pending is None:
            return
        transition, self.pending = self.pending, None
        bootstrapped = self._future(future) if has_future(transition.success, transition.terminal) else None
        transition.label = target_value(transition.reward, self.config.gamma, bootstrapped)
        self.learn(transition)

    @contextlib.contextmanager
    def learning_meanwhile(self, next_decision: Decision) -> Iterator[None]:
        """`label_pending(next_decision)` on the learner's thread while the body runs in the caller's
        (which owns the arm's connection and the camera's GL context); both are done on exit.
        The result is the same as calling it before the body: the body does not touch the network,
        the replay or the policy's generator."""
        if self._thread is None:
            self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="learner")
        learning = self._thread.submit(self.label_pending, next_decision)
        try:
            yield
        finally:
            error = learning.exception()  # waits; an error of the body goes first
        if error is not None:
            raise error

    # -- several cells feeding one learner -------------------------------------------------------
    @contextlib.contextmanager
    def stream(self, key: int) -> Iterator[None]:
        """Within it, the action waiting for its label and the last observation are those of cell
        `key` (each cell's next decision labels its own previous action); updates are shared."""
        self.pending, self._last_next = self._streams.pop(key, (None, None))
        try:
            yield
        finally:
            self._streams[key] = (self.pending, self._last_next)
            self.pending, self._last_next = None, None

    def stream_observation(self, key: int) -> Heightmaps | None:
        """The current observation of cell `key` (its last action's outcome; outside `stream`)."""
        last = self._streams.get(key, (None, None))[1]
        return None if last is None else last[0]

    def adopt_stream_observation(self, key: int, heightmaps: Heightmaps, obs_id: int) -> None:
        """After a resume: cell `key`'s current observation is the stored one with this id."""
        pending = self._streams.get(key, (None, None))[0]
        self._streams[key] = (pending, (heightmaps, obs_id))

    # -- updates ---------------------------------------------------------------------------------
    def learn(self, transition: Transition) -> None:
        """VPG: one step on the executed action, then replay (the config says how much and how)."""
        self.last_loss = self.backprop([transition], [transition.label])
        self.replay.add(transition)
        if self.config.replay:
            for _ in range(self.config.replay_updates):
                self._replay_once(transition)
        self.updates += 1
        if self.config.epsilon_decay < 1.0:
            decayed = self.policy.epsilon * self.config.epsilon_decay
            self.policy.epsilon = max(self.config.epsilon_min, decayed)

    def _replay_once(self, transition: Transition) -> None:
        config, rng = self.config, self.policy.rng
        if config.replay_rule == "balanced":
            samples = self.replay.sample_balanced(config.replay_batch, rng)
        else:
            drawn = [self.replay.sample(transition.kind, transition.success, rng)
                     for _ in range(config.replay_batch)]
            samples = [sample for sample in drawn if sample is not None]
        if not samples:
            return
        labels = [self._relabel(sample) if config.recompute_replay_labels else sample.label
                  for sample in samples]
        symmetries = [random_symmetry(rng) for _ in samples] if config.augment else None
        self.backprop(samples, labels, symmetries)

    def _relabel(self, sample: Transition) -> float:
        if not has_future(sample.success, sample.terminal):
            return sample.label
        next_state = self.store.get(sample.next_id)
        future = masked_max(self.policy.q_maps(next_state), action_masks(next_state, self.config.mask))
        sample.label = target_value(sample.reward, self.config.gamma, self._future(future))
        return sample.label

    def _future(self, future: float) -> float:
        return bounded(future, self.config.gamma, GRASP_REWARD) if self.config.bound_target else future

    def backprop(self, transitions: list[Transition], labels: list[float],
                 symmetries: list[Symmetry] | None = None) -> float:
        """One optimiser step on the mean over `transitions` of each one's Huber loss at its executed
        pixel and rotation(s), each seen under its symmetry if given; returns that loss and refreshes
        the transitions' predicted Q (their surprise for the replay ranking)."""
        device, num_rotations = self.policy.device, self.config.num_rotations
        self.net.train()
        losses = []
        for kind in PRIMITIVES:
            rows = [i for i, t in enumerate(transitions) if t.kind == kind]
            if not rows:
                continue
            colors, depths, images, rotations, pixels, targets, firsts = [], [], [], [], [], [], []
            for i in rows:
                state, pixel, rotation = self.store.get(transitions[i].state_id), transitions[i].pixel, \
                    transitions[i].rotation
                if symmetries is not None:
                    symmetry = symmetries[i]
                    state = symmetry.heightmaps(state)
                    pixel = symmetry.pixel(pixel, state.depth.shape[0])
                    rotation = symmetry.rotation(rotation, num_rotations)
                color, depth = heightmaps_to_tensors(state, device)
                firsts.append(len(rotations))
                for trained in executed_rotations(kind, rotation, num_rotations):
                    images.append(len(colors))
                    rotations.append(trained)
                    pixels.append(pixel)
                    targets.append(labels[i])
                colors.append(color)
                depths.append(depth)
            with autocast(device, self.config.precision):
                q = self.net.nets[kind].forward_rows(torch.cat(colors), torch.cat(depths), rotations, images)
            loss, predicted = huber_at_pixels(q.float(), pixels, targets)
            losses.append(loss)
            values = predicted.detach().tolist()
            for i, first in zip(rows, firsts, strict=True):
                transitions[i].predicted = float(values[first])
        loss = torch.stack(losses).sum() / len(transitions)
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.optimiser.step()
        return float(loss.detach())

    # -- checkpointing ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        state = {
            "optimiser": self.optimiser.state_dict(),
            "replay": self.replay.state_dict(),
            "pending": None if self.pending is None else PrioritisedReplay.row(self.pending),
            "next_obs_id": self.next_obs_id,
            "last_next_id": None if self._last_next is None else self._last_next[1],
            "updates": self.updates,
            "recorded": self.recorded,
            "epsilon": self.policy.epsilon,
        }
        if self._streams:  # only with several cells: a single loop's checkpoint is as it was
            state["streams"] = [[key, None if pending is None else PrioritisedReplay.row(pending),
                                 None if last is None else last[1]]
                                for key, (pending, last) in sorted(self._streams.items())]
        return state

    def stream_observation_ids(self) -> dict[int, int]:
        """cell -> id of its current observation, as the checkpoint loaded said (for a resume)."""
        return dict(self._stream_ids)

    def load_state_dict(self, state: dict) -> None:
        self.optimiser.load_state_dict(state["optimiser"])
        self.replay.load_state_dict(state["replay"])
        self.pending = None if state["pending"] is None else PrioritisedReplay.from_row(state["pending"])
        self.next_obs_id = state["next_obs_id"]
        self.updates = state["updates"]
        self.recorded = state["recorded"]
        self.policy.epsilon = state["epsilon"]
        self._last_next = None
        self._streams = {int(key): (None if row is None else PrioritisedReplay.from_row(row), None)
                         for key, row, _ in state.get("streams", [])}
        self._stream_ids = {int(key): obs_id for key, _, obs_id in state.get("streams", [])
                            if obs_id is not None}

    def adopt_next_observation(self, heightmaps: Heightmaps, obs_id: int) -> None:
        """After a resume: the current observation is the stored one with this id (no re-write)."""
        self._last_next = (heightmaps, obs_id)
