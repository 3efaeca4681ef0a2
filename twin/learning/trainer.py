"""The training loop of `twin train`: act, learn, log, checkpoint, once per step.

Run folder layout:
  run.json              settings, learning config, versions (written once)
  checkpoint.pt         model, optimiser, replay records, all RNG states, counters (every step, atomic)
  observations/         the heightmaps the replay refers to (one immutable file each)
  transitions.jsonl     one row per step: action, pixel, rotation, Q, reward, outcome, loss, ...
  learning_curve.png    rolling grasp success against steps

Exact resume: the checkpoint is written after the step's log row, so a kill at any moment loses at
most the step in flight; on resume the log is cut back to the checkpoint's step count, the RNG
states are restored, and the simulated scene is rebuilt by resetting the episode with its recorded
seed and replaying the episode's recorded primitives (the env is deterministic for a seed and an
action sequence), so the run continues exactly as if it had never stopped.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import torch

from twin.atomic import write_text_atomic
from twin.config import load_cell_config
from twin.env import DONE_LEFT
from twin.errors import ConfigError
from twin.events import DecisionEvent, ObservationEvent, OutcomeEvent
from twin.learning.agent import LearnedPolicy
from twin.learning.checkpoint import capture_rng_states, load_checkpoint, restore_rng_states, save_checkpoint
from twin.learning.config import LearningConfig
from twin.learning.curves import WINDOW, rolling_grasp_success, save_learning_curve, steps_to_threshold
from twin.learning.learner import Learner
from twin.learning.network import PushGraspNet
from twin.learning.observations import ObservationStore
from twin.learning.transitions_log import TRANSITIONS, transition_row
from twin.types import Outcome, Primitive, Workspace

if TYPE_CHECKING:
    from tqdm import tqdm

CHECKPOINT = "checkpoint.pt"
CURVE = "learning_curve.png"
RUN_INFO = "run.json"
RESUME_KEYS = ("settings", "config", "model", "learner", "state", "rng")  # what --resume reads


@dataclass(frozen=True)
class TrainSettings:
    scenario: str
    steps: int
    seed: int
    cell: str | None = None
    camera_noise: bool = True
    curve_every: int = 50


@dataclass
class TrainState:
    """Loop counters that the checkpoint carries besides the learner."""

    step: int = 0
    episode: int = 0
    in_episode: bool = False
    episode_actions: list[dict] = field(default_factory=list)
    grasp_steps: list[int] = field(default_factory=list)
    grasp_successes: list[bool] = field(default_factory=list)


def episode_seed(run_seed: int, episode: int) -> int:
    return int(np.random.SeedSequence([run_seed, episode]).generate_state(1)[0])


def write_json_atomic(path: Path, data: Any) -> None:
    """Indented JSON with no final newline (the format of the committed learning results)."""
    write_text_atomic(path, json.dumps(data, indent=2))


def training_outcome(result: Any, config: LearningConfig) -> Outcome:
    """The outcome the learner is given: with lost_object_fails, no reward for an action after which
    an object left the workspace (VPG rewards a push for any change, one that sweeps an object off
    the table included)."""
    outcome = result.outcome
    if config.lost_object_fails and result.done_reason == DONE_LEFT and outcome.reward:
        outcome = replace(outcome, reward=0.0)
    return outcome


def workspace_of(settings: TrainSettings) -> Workspace:
    return load_cell_config(settings.cell).workspace.bounds


def primitive_to_dict(primitive: Primitive) -> dict:
    return {"kind": primitive.kind, "position": list(primitive.position), "angle": primitive.angle,
            "pixel": list(primitive.pixel) if primitive.pixel else None, "rotation": primitive.rotation}


def primitive_from_dict(row: dict) -> Primitive:
    return Primitive(kind=row["kind"], position=tuple(row["position"]), angle=row["angle"],
                     pixel=tuple(row["pixel"]) if row["pixel"] else None, rotation=row["rotation"])


def training_policy(net: PushGraspNet, config: LearningConfig, seed: int) -> LearnedPolicy:
    """The policy that explores while the run learns, with the guards the config asks for."""
    return LearnedPolicy(net, config, np.random.default_rng(seed), avoid_repeats=config.avoid_repeats,
                         max_pushes=config.max_pushes or None, keep_in=config.keep_in)


def machine_info() -> dict:
    return {"machine": platform.machine(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "torch": torch.__version__, "python": platform.python_version(),
            "torch_threads": torch.get_num_threads()}


class Trainer:
    """Owns one run folder; `new` starts a run, `resume` continues one exactly."""

    def __init__(self, run_dir: Path, env: Any, policy: LearnedPolicy, learner: Learner,
                 settings: TrainSettings, state: TrainState) -> None:
        self.run_dir = Path(run_dir)
        self.env = env
        self.policy = policy
        self.learner = learner
        self.settings = settings
        self.state = state
        self.observation = None  # heightmaps of the current state, None between episodes
        self.bus = None  # a twin.events.EventBus to publish each step on (`twin train --record`)

    @classmethod
    def new(cls, run_dir: Path, make_env: Callable[[TrainSettings], Any], settings: TrainSettings,
            config: LearningConfig) -> Trainer:
        run_dir = Path(run_dir)
        if run_dir.exists() and not run_dir.is_dir():
            raise ConfigError(f"--out {run_dir} is a file; expected a run folder (new, or without a run)")
        if (run_dir / CHECKPOINT).exists():
            raise ConfigError(f"{run_dir} already holds a run; use --resume {run_dir} or another --out")
        outermost_new = next((p for p in reversed((run_dir, *run_dir.parents)) if not p.exists()), None)
        run_dir.mkdir(parents=True, exist_ok=True)
        try:  # a run that cannot start leaves no half-made folder behind
            torch.manual_seed(settings.seed)
            np.random.seed(settings.seed % 2**32)
            import random

            random.seed(settings.seed)
            env = make_env(settings)
            policy = training_policy(config.make_network(), config, settings.seed)
            learner = Learner(policy, ObservationStore(run_dir / "observations", workspace_of(settings)))
            write_json_atomic(run_dir / RUN_INFO, {"settings": asdict(settings), "config": config.to_dict(),
                                                   "machine": machine_info()})
            (run_dir / TRANSITIONS).write_text("")
        except BaseException:
            if outermost_new is not None:
                shutil.rmtree(outermost_new, ignore_errors=True)
            raise
        return cls(run_dir, env, policy, learner, settings, TrainState())

    @classmethod
    def resume(cls, run_dir: Path, make_env: Callable[[TrainSettings], Any],
               steps: int | None = None) -> Trainer:
        run_dir = Path(run_dir)
        payload = load_checkpoint(run_dir / CHECKPOINT, require=RESUME_KEYS)
        settings = TrainSettings(**payload["settings"])
        if steps is not None:
            settings = TrainSettings(**{**asdict(settings), "steps": steps})
        config = LearningConfig.from_dict(payload["config"])
        env = make_env(settings)
        net = config.make_network()
        net.load_state_dict(payload["model"])
        policy = training_policy(net, config, settings.seed)
        policy.load_state_dict(payload.get("policy", {}))
        learner = Learner(policy, ObservationStore(run_dir / "observations", workspace_of(settings)))
        learner.load_state_dict(payload["learner"])
        state = TrainState(**payload["state"])
        trainer = cls(run_dir, env, policy, learner, settings, state)
        trainer._truncate_log(state.step)
        if state.in_episode:
            env.reset(settings.scenario, seed=episode_seed(settings.seed, state.episode))
            for action in state.episode_actions:
                env.step(primitive_from_dict(action))
            obs_id = payload["learner"]["last_next_id"]
            trainer.observation = learner.store.get(obs_id)
            learner.adopt_next_observation(trainer.observation, obs_id)
        restore_rng_states(payload["rng"], policy.rng)
        return trainer

    # -- the loop --------------------------------------------------------------------------------
    def run(self, progress: bool = True, stop_when: Callable[[Trainer], bool] | None = None) -> dict:
        """Train until settings.steps (or until `stop_when(self)` is true after a step)."""
        from tqdm import tqdm

        bar = tqdm(total=self.settings.steps, initial=self.state.step, disable=not progress,
                   desc=f"train {self.policy.config.mask}", unit="step", dynamic_ncols=True)
        with open(self.run_dir / TRANSITIONS, "a") as log:
            while self.state.step < self.settings.steps:
                if self.keep_step(self.train_step(), log, bar, stop_when):
                    break
        bar.close()
        self.save_curve()
        return self.summary()

    def keep_step(self, row: dict, log: IO[str], bar: tqdm,
                  stop_when: Callable[[Trainer], bool] | None) -> bool:
        """After each executed action: its row logged, the checkpoint saved (a crash costs at most
        this step), the curve now and then, the progress bar; True when `stop_when` ends the run."""
        log.write(json.dumps(row) + "\n")
        log.flush()
        self.save()
        if self.state.step % self.settings.curve_every == 0:
            self.save_curve()
        bar.update(1)
        rate = self.rolling_success()
        bar.set_postfix(grasp="-" if rate is None else f"{rate:.0%}", eps=f"{self.policy.epsilon:.2f}")
        return stop_when is not None and stop_when(self)

    def train_step(self) -> dict:
        """One step, in order: observe, decide, act while labelling and learning from the previous
        action, record this one (learned now, or with the next step when its label waits)."""
        started = time.perf_counter()
        state = self.state
        if not state.in_episode:
            observation = self.env.reset(self.settings.scenario,
                                         seed=episode_seed(self.settings.seed, state.episode))
            self.observation = observation.heightmaps
            self._publish_observation(observation)
            state.in_episode = True
            state.episode_actions = []
        self.learner.last_loss = None
        decision = self.policy.decide(self.observation)
        self._publish(DecisionEvent(state.step, state.episode, decision.primitive, decision.q_value,
                                    decision.q_maps, decision.masks, decision.epsilon, decision.explored))
        # act; meanwhile, on the learner's thread: label the previous action (its target needed this
        # state's values), backprop, replay
        with self.learner.learning_meanwhile(decision):
            result = self.env.step(decision.primitive)
        outcome = training_outcome(result, self.policy.config)
        self.policy.observe_outcome(decision, outcome, result.observation.heightmaps, terminal=result.done)
        transition = self.learner.record(self.observation, decision, outcome, result.observation.heightmaps,
                                         terminal=result.done)
        primitive = decision.primitive
        if primitive.kind == "grasp":
            state.grasp_steps.append(state.step)
            state.grasp_successes.append(bool(outcome.success))
        row = transition_row(state.step, state.episode, transition, outcome, q=decision.q_value,
                             explored=decision.explored, epsilon=decision.epsilon,
                             loss=self.learner.last_loss,
                             grasp_success_rolling=self.rolling_success(), done=result.done,
                             done_reason=result.done_reason, wall_s=time.perf_counter() - started)
        self._publish(OutcomeEvent(state.step, state.episode, outcome, row["grasp_success_rolling"],
                                   self.learner.last_loss))
        self._publish_observation(result.observation)
        state.episode_actions.append(primitive_to_dict(primitive))
        state.step += 1
        if result.done:
            state.episode += 1
            state.in_episode = False
            self.observation = None
        else:
            self.observation = result.observation.heightmaps
        return row

    def _publish(self, event: Any) -> None:
        if self.bus is not None:
            self.bus.publish(event)

    def _publish_observation(self, observation: Any) -> None:
        if self.bus is not None:
            self.bus.publish(ObservationEvent(self.state.step, self.state.episode, observation.frame,
                                              observation.heightmaps, observation.camera_pose))

    # -- persistence -----------------------------------------------------------------------------
    def save(self) -> None:
        save_checkpoint(self.run_dir / CHECKPOINT, self.checkpoint_payload())

    def checkpoint_payload(self) -> dict[str, Any]:
        """What the checkpoint holds (`twin train --actors` adds its cells' snapshots)."""
        return {
            "model": self.policy.net.state_dict(),
            "config": self.policy.config.to_dict(),
            "settings": asdict(self.settings),
            "learner": self.learner.state_dict(),
            "policy": self.policy.state_dict(),
            "state": asdict(self.state),
            "rng": capture_rng_states(self.policy.rng),
        }

    def _truncate_log(self, rows: int) -> None:
        path = self.run_dir / TRANSITIONS
        lines = path.read_text().splitlines(keepends=True) if path.exists() else []
        complete = [line for line in lines if line.endswith("\n")][:rows]
        if len(complete) < rows:
            raise ConfigError(f"{path} has {len(complete)} rows but the checkpoint is at step {rows}")
        write_text_atomic(path, "".join(complete))

    def rolling_success(self) -> float | None:
        if not self.state.grasp_successes:
            return None
        _, rates, _ = rolling_grasp_success(self.state.grasp_steps, self.state.grasp_successes)
        return float(rates[-1])

    def save_curve(self) -> None:
        config = self.policy.config
        label = f"{config.mask} mask{' + clear jaws' if config.clear_jaws else ''}, seed {self.settings.seed}"
        curve = {label: (self.state.grasp_steps, self.state.grasp_successes)}
        save_learning_curve(self.run_dir / CURVE, curve,
                            title=f"{self.settings.scenario}, {self.policy.config.backbone} backbone")

    def summary(self) -> dict:
        return {
            "steps": self.state.step, "episodes": self.state.episode,
            "grasp_attempts": len(self.state.grasp_successes),
            "grasp_success_rolling": self.rolling_success(),
            "steps_to_80": steps_to_threshold(self.state.grasp_steps, self.state.grasp_successes),
            "window": WINDOW,
        }
