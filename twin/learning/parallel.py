"""`twin train --actors N`: N simulated cells as Ray actors feeding one learner.

Each cell (`CellActor`) is the acting half of `Trainer.train_step` on its own simulated cell:
observe, decide with the weights the learner last broadcast, act, and send back what happened (the
observations, the decision's primitive and Q, the outcome, and max Q(s) of the decision, which labels
the cell's previous action, as in VPG's single loop). The learner (`ParallelTrainer`, this process)
keeps the paper's update rule, prioritised replay, checkpointing and exact resume: it handles one
cell's step at a time, as they arrive, exactly as the single loop's learning half does (label the
cell's previous action with that max, record this one, train), logs it, checkpoints, and hands the
cell its next step, with new weights every `broadcast_every` learner updates.

Exact resume: the checkpoint is written after each handled step and holds, besides the single loop's
payload, each cell's snapshot after its last handled step (its episode, the actions of that episode,
its guards and its random generator) and each cell's pending action. A kill at any moment loses only
steps in flight, which no log row and no replay record holds: on resume each cell is rebuilt from its
snapshot (reset with the episode's seed, the episode's primitives replayed, as the single loop does)
and does that step again. So no transition is lost or doubled. Which cell's step arrives first is up
to the machines, so an N-cell run is not bit-reproducible the way the single loop is.

Cell k's j-th episode has the id j * N + k and the single loop's episode seed of that id.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from twin.distributed import RaySettings, connect
from twin.errors import ConfigError
from twin.learning.checkpoint import load_checkpoint
from twin.learning.config import LearningConfig
from twin.learning.labels import masked_max
from twin.learning.trainer import (
    CHECKPOINT,
    RUN_INFO,
    TRANSITIONS,
    Trainer,
    TrainSettings,
    episode_seed,
    primitive_from_dict,
    primitive_to_dict,
    training_outcome,
    training_policy,
    write_json_atomic,
)
from twin.learning.transitions_log import transition_row
from twin.policies.base import Decision
from twin.types import Heightmaps, Outcome


@dataclass(frozen=True)
class ActorSettings:
    """How many cells act, and how often they get the learner's weights (in learner updates)."""

    actors: int = 2
    broadcast_every: int = 1

    def __post_init__(self) -> None:
        if self.actors < 1:
            raise ConfigError(f"--actors {self.actors}: expected at least 1")
        if self.broadcast_every < 1:
            raise ConfigError(f"--broadcast-every {self.broadcast_every}: expected at least 1")


@dataclass
class CellSnapshot:
    """One cell after its last handled step: all a resume needs to rebuild it."""

    index: int
    episodes: int = 0  # episodes it finished
    in_episode: bool = False
    episode_actions: list[dict] = field(default_factory=list)
    policy: dict = field(default_factory=dict)  # LearnedPolicy.state_dict(): the guards
    rng: dict = field(default_factory=dict)  # its exploration generator's state

    def episode_id(self, actors: int) -> int:
        return self.episodes * actors + self.index


@dataclass
class CellReport:
    """One executed action, from a cell to the learner."""

    cell: int
    episode: int
    state: Heightmaps | None  # the reset's observation at an episode's first step, else None (the last)
    next_state: Heightmaps
    decision: Decision  # primitive, Q, explored, epsilon (no maps: the learner needs none)
    future: float  # max Q over the state it decided on: the label's future for its previous action
    outcome: Outcome
    done: bool
    done_reason: str
    snapshot: CellSnapshot
    act_s: float


def is_parallel_run(run_dir: Path) -> bool:
    """Whether the run in this folder has several cells (its run.json says how many)."""
    try:
        return "actors" in json.loads((Path(run_dir) / RUN_INFO).read_text())
    except (OSError, ValueError):
        return False  # no run here, or not ours: the single loop's resume says what is wrong


def cell_seed(run_seed: int, index: int) -> int:
    return int(np.random.SeedSequence([run_seed, 1 + index]).generate_state(1)[0])


class CellActor:
    """One simulated cell acting for the learner (a Ray actor): the env and policy of the single loop."""

    def __init__(self, settings: TrainSettings, config: LearningConfig, actors: int, threads: int,
                 snapshot: CellSnapshot, observation: Heightmaps | None, weights: dict, version: int) -> None:
        import torch

        from twin.learning.simenv import SimTrainingEnv

        torch.set_num_threads(threads)
        self.settings, self.config, self.actors = settings, config, actors
        self.env = SimTrainingEnv(settings.cell, settings.seed, settings.camera_noise)
        self.policy = training_policy(config.make_network(), config, cell_seed(settings.seed, snapshot.index))
        self.policy.net.load_state_dict(weights)
        self.version = version
        self.snapshot = snapshot
        if observation is not None:  # Ray hands arrays over read-only; torch wants to own writable ones
            observation = replace(observation, color=observation.color.copy(), depth=observation.depth.copy())
        self.observation = observation
        self.policy.load_state_dict(snapshot.policy)
        if snapshot.rng:
            self.policy.rng.bit_generator.state = snapshot.rng
        if snapshot.in_episode:  # rebuild the scene: the episode's seed and its primitives again
            self.env.reset(settings.scenario, seed=episode_seed(settings.seed, snapshot.episode_id(actors)))
            for action in snapshot.episode_actions:
                self.env.step(primitive_from_dict(action))

    def step(self, epsilon: float, weights: dict | None = None, version: int = -1) -> CellReport:
        """Observe (reset between episodes), decide, act: the acting half of Trainer.train_step."""
        started = time.perf_counter()
        if weights is not None:
            self.policy.net.load_state_dict(weights)
            self.version = version
        self.policy.epsilon = epsilon
        snapshot = self.snapshot
        episode = snapshot.episode_id(self.actors)
        state = None
        if not snapshot.in_episode:
            seed = episode_seed(self.settings.seed, episode)
            state = self.env.reset(self.settings.scenario, seed=seed).heightmaps
            self.observation = state
            snapshot = replace(snapshot, in_episode=True, episode_actions=[])
        decision = self.policy.decide(self.observation)
        result = self.env.step(decision.primitive)
        outcome = training_outcome(result, self.config)
        self.policy.observe_outcome(decision, outcome, result.observation.heightmaps, terminal=result.done)
        actions = [*snapshot.episode_actions, primitive_to_dict(decision.primitive)]
        if result.done:
            snapshot = replace(snapshot, episodes=snapshot.episodes + 1, in_episode=False, episode_actions=[])
        else:
            snapshot = replace(snapshot, episode_actions=actions)
        self.snapshot = replace(snapshot, policy=self.policy.state_dict(),
                                rng=self.policy.rng.bit_generator.state)
        self.observation = result.observation.heightmaps
        slim = Decision(primitive=decision.primitive, q_value=decision.q_value, explored=decision.explored,
                        epsilon=decision.epsilon)
        return CellReport(snapshot.index, episode, state, result.observation.heightmaps, slim,
                          masked_max(decision.value_maps, decision.masks), outcome, result.done,
                          result.done_reason, self.snapshot, time.perf_counter() - started)


class ParallelTrainer(Trainer):
    """The learner of an N-cell run; the cells are Ray actors, this process trains and checkpoints."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.actor_settings = ActorSettings()
        self.ray_settings = RaySettings()
        self.snapshots: list[CellSnapshot] = []
        self.actors: list[Any] = []
        self.versions: list[int] = []
        self._weights: tuple[int, Any] | None = None  # (version, Ray reference) last broadcast
        self.learner_busy_s = 0.0  # this process's time handling steps (learning, log, checkpoint)

    @classmethod
    def start(cls, run_dir: Path, settings: TrainSettings, config: LearningConfig, actors: ActorSettings,
              ray: RaySettings) -> ParallelTrainer:
        """A new run (the single loop's folder, checkpoint and log) whose cells are Ray actors."""
        trainer = cls.new(run_dir, lambda _settings: None, settings, config)
        trainer.actor_settings, trainer.ray_settings = actors, ray
        trainer.snapshots = [CellSnapshot(index) for index in range(actors.actors)]
        info = json.loads((trainer.run_dir / RUN_INFO).read_text())
        write_json_atomic(trainer.run_dir / RUN_INFO, {**info, "actors": asdict(actors)})
        return trainer

    @classmethod
    def continue_run(cls, run_dir: Path, ray: RaySettings, steps: int | None = None,
                     actors: int | None = None) -> ParallelTrainer:
        """Resume an N-cell run exactly where its checkpoint stands (cells rebuilt from snapshots);
        `actors`, when given, must be the run's N (episode ids and seeds depend on it)."""
        payload = load_checkpoint(Path(run_dir) / CHECKPOINT)
        if "actors" not in payload:
            raise ConfigError(f"{run_dir} is a single-cell run: resume it without --actors")
        settings = ActorSettings(**payload["actors"]["settings"])
        if actors is not None and actors != settings.actors:
            raise ConfigError(f"{run_dir} is a run of {settings.actors} cells: resume it with --actors "
                              f"{settings.actors} or without --actors")
        trainer = cls.resume(run_dir, lambda _settings: None, steps=steps)
        trainer.actor_settings = settings
        trainer.ray_settings = ray
        trainer.snapshots = [CellSnapshot(**row) for row in payload["actors"]["cells"]]
        for key, obs_id in trainer.learner.stream_observation_ids().items():
            trainer.learner.adopt_stream_observation(key, trainer.learner.store.get(obs_id), obs_id)
        return trainer

    # -- the loop --------------------------------------------------------------------------------
    def run(self, progress: bool = True, stop_when: Callable[[Trainer], bool] | None = None) -> dict:
        """Train until settings.steps: each cell's step handled as it arrives, then its next asked."""
        from tqdm import tqdm

        ray = connect(self.ray_settings, cpus=self.actor_settings.actors * self.ray_settings.threads_per_run)
        self._start_actors(ray)
        bar = tqdm(total=self.settings.steps, initial=self.state.step, disable=not progress,
                   desc=f"train {self.policy.config.mask} x{self.actor_settings.actors}", unit="step",
                   dynamic_ncols=True)
        in_flight = {self._ask(ray, cell): cell for cell in range(self.actor_settings.actors)}
        last = time.perf_counter()
        try:
            with open(self.run_dir / TRANSITIONS, "a") as log:
                while self.state.step < self.settings.steps:
                    [ref], _ = ray.wait(list(in_flight), num_returns=1)
                    del in_flight[ref]
                    busy = time.perf_counter()
                    row = self.learn_from(ray.get(ref))
                    now = time.perf_counter()
                    row["wall_s"], last = round(now - last, 4), now  # the learner's time per executed action
                    stop = self.keep_step(row, log, bar, stop_when)
                    self.learner_busy_s += time.perf_counter() - busy
                    if stop:
                        break
                    if self.state.step + len(in_flight) < self.settings.steps:
                        in_flight[self._ask(ray, row["cell"])] = row["cell"]
        finally:
            bar.close()
            for actor in self.actors:  # steps still in flight are dropped: a resume does them again
                ray.kill(actor)
            self.actors = []
        self.save_curve()
        return {**self.summary(), "actors": self.actor_settings.actors,
                "learner_updates": self.learner.updates}

    def learn_from(self, report: CellReport) -> dict:
        """The learning half of Trainer.train_step for one cell's action: label that cell's previous
        action with the max Q the cell decided this one with, record this one (training on it when it
        has no future), and log it."""
        state, learner = self.state, self.learner
        learner.last_loss = None
        observation = report.state
        if observation is None:  # the episode goes on: the state is the cell's last outcome
            observation = learner.stream_observation(report.cell)
        with learner.stream(report.cell):
            learner.label_pending_with(report.future)
            transition = learner.record(observation, report.decision, report.outcome, report.next_state,
                                        terminal=report.done)
        if report.decision.primitive.kind == "grasp":
            state.grasp_steps.append(state.step)
            state.grasp_successes.append(bool(report.outcome.success))
        row = transition_row(state.step, report.episode, transition, report.outcome,
                             q=report.decision.q_value, explored=report.decision.explored,
                             epsilon=report.decision.epsilon,
                             loss=learner.last_loss, grasp_success_rolling=self.rolling_success(),
                             done=report.done, done_reason=report.done_reason, wall_s=report.act_s)
        row["cell"] = report.cell
        row["act_s"] = round(report.act_s, 4)  # the cell's time to observe, decide and act
        self.snapshots[report.cell] = report.snapshot
        state.step += 1
        if report.done:
            state.episode += 1
        return row

    def _start_actors(self, ray: Any) -> None:
        remote = ray.remote(num_cpus=self.ray_settings.threads_per_run, max_restarts=0)(CellActor)
        version, weights = self._broadcast(ray)
        # files by absolute path: a cell on another machine does not share this working directory
        settings = self.settings
        if settings.cell:
            settings = replace(settings, cell=str(Path(settings.cell).resolve()))
        if Path(settings.scenario).is_file():  # an arrangement file
            settings = replace(settings, scenario=str(Path(settings.scenario).resolve()))
        self.actors = [remote.remote(settings, self.policy.config, self.actor_settings.actors,
                                     self.ray_settings.threads_per_run, snapshot,
                                     self.learner.stream_observation(snapshot.index), weights, version)
                       for snapshot in self.snapshots]
        self.versions = [version] * len(self.actors)

    def _broadcast(self, ray: Any) -> tuple[int, Any]:
        """The weights of every `broadcast_every` learner updates, put in Ray's object store once."""
        version = self.learner.updates // self.actor_settings.broadcast_every
        if self._weights is None or self._weights[0] != version:
            weights = {name: tensor.detach().cpu() for name, tensor in self.policy.net.state_dict().items()}
            self._weights = (version, ray.put(weights))
        return self._weights

    def _ask(self, ray: Any, cell: int) -> Any:
        version, weights = self._broadcast(ray)
        if self.versions[cell] == version:
            return self.actors[cell].step.remote(self.policy.epsilon)
        self.versions[cell] = version
        return self.actors[cell].step.remote(self.policy.epsilon, weights, version)

    # -- persistence -----------------------------------------------------------------------------
    def checkpoint_payload(self) -> dict[str, Any]:
        """The single loop's checkpoint plus the cells' snapshots (one atomic file)."""
        return {**super().checkpoint_payload(),
                "actors": {"settings": asdict(self.actor_settings),
                           "cells": [asdict(snapshot) for snapshot in self.snapshots]}}
