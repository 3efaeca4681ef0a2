"""The runtime loop: episodes of observe -> decide -> step, published as events; and `twin run`.

The loop owns the order of things. Viewers and recorders only subscribe to the EventBus (bounded,
drop-oldest queues), so they can never slow the arm; they steer the loop only through RunControl
(pause, resume, single step, stop), which the loop checks before every action.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from twin.env import CellEnv, StepResult
from twin.errors import TwinError
from twin.events import (
    RECORDED_STATE_HZ,
    DecisionEvent,
    EpisodeEvent,
    EventBus,
    ObservationEvent,
    OutcomeEvent,
)
from twin.interfaces import Sink, SinkStarter
from twin.metrics import ACTION_LIMIT_REASON, TrialRecord, action_limit, summarize
from twin.policies import Decision, Policy

if TYPE_CHECKING:  # MuJoCo is imported only when a sim run starts
    from twin.sim.arm import SimArm
    from twin.sim.world import SimWorld

ROLLING_GRASPS = 200  # the learning curve's window (method notes)
# Joint states per wall second while a live viewer is open: the Viser page redraws the arm 36 times
# a second (viewer.viser_viewer.JOINT_RATE_HZ), and states a little faster than that give every
# redraw a new one.
LIVE_STATE_HZ = 45.0
# States per batch while only recording: one event per motion command, as a rule (twin.sim.arm).
RECORDED_STATE_BATCH = 64


class RunControl:
    """Pause / resume / single-step / stop for a running loop; safe to call from any thread."""

    def __init__(self, rate_window: int = 20) -> None:
        self._condition = threading.Condition()
        self._paused = False
        self._steps_granted = 0
        self._stop = False
        self.step_count = 0
        self._action_times: deque[float] = deque(maxlen=rate_window)
        self._stop_callbacks: list[Callable[[], None]] = []

    def pause(self) -> None:
        with self._condition:
            self._paused = True
            self._condition.notify_all()

    def resume(self) -> None:
        with self._condition:
            self._paused = False
            self._condition.notify_all()

    def single_step(self) -> None:
        """Let exactly one more action run, then stay paused."""
        with self._condition:
            self._paused = True
            self._steps_granted += 1
            self._condition.notify_all()

    def request_stop(self) -> None:
        """Stop before the next action, and tell `on_stop` listeners at once (once)."""
        with self._condition:
            if self._stop:
                return
            self._stop = True
            self._condition.notify_all()
        for callback in self._stop_callbacks:
            callback()

    def on_stop(self, callback: Callable[[], None]) -> None:
        """Call `callback` when a stop is requested: real mode aborts the arm's motion there."""
        self._stop_callbacks.append(callback)

    @property
    def is_paused(self) -> bool:
        return self._paused

    @property
    def stop_requested(self) -> bool:
        return self._stop

    def wait_turn(self, timeout: float | None = None) -> bool:
        """Block while paused (unless a single step was granted). False when a stop was requested
        (or the timeout passed while paused): the loop should end."""
        with self._condition:
            ready = self._condition.wait_for(
                lambda: self._stop or not self._paused or self._steps_granted > 0, timeout=timeout)
            if self._stop or not ready:
                return False
            if self._paused:
                self._steps_granted -= 1
            return True

    def record_action(self) -> None:
        self.step_count += 1
        self._action_times.append(time.perf_counter())

    @property
    def actions_per_second(self) -> float:
        """Actions per wall second over the last few actions (0 before two actions)."""
        if len(self._action_times) < 2:
            return 0.0
        span = self._action_times[-1] - self._action_times[0]
        return (len(self._action_times) - 1) / span if span > 0 else 0.0


ProgressFn = Callable[[int, int, StepResult, TrialRecord], None]


class Runner:
    """Runs episodes of a policy in an env and publishes every observation, decision and outcome."""

    def __init__(
        self,
        env: CellEnv,
        policy: Policy,
        bus: EventBus | None = None,
        control: RunControl | None = None,
        progress: ProgressFn | None = None,
        max_actions: int | None = None,
        learner: Any = None,
    ) -> None:
        self.env = env
        self.policy = policy
        self.learner = learner  # a twin.learning.learner.Learner to keep training (`--train`, `--learn`)
        self.bus = bus if bus is not None else EventBus()
        self.control = control if control is not None else RunControl()
        self.progress = progress
        self.max_actions = max_actions  # per trial; None: twin.metrics.action_limit of its objects
        self._grasp_results: deque[bool] = deque(maxlen=ROLLING_GRASPS)

    def run(self, scenario: Any, episodes: int, seed: int) -> list[TrialRecord]:
        """Episode i uses seed + i, so any one episode can be replayed on its own."""
        trials = []
        for episode in range(episodes):
            trial = self.run_episode(scenario, seed + episode, episode)
            trials.append(trial)
            if self.control.stop_requested:
                break
        return trials

    def run_episode(self, scenario: Any, seed: int, episode: int = 0) -> TrialRecord:
        observation = self.env.reset(scenario, seed)
        trial = TrialRecord(n_objects=self.env.n_objects)
        self._publish_observation(observation, episode)
        max_actions = self.max_actions or action_limit(trial.n_objects)
        while True:
            if not self.control.wait_turn():
                trial.reason = "stopped"
                break
            decision = self.policy.decide(observation.heightmaps)
            self._publish_decision(decision, episode)
            learner = self.learner
            learning = contextlib.nullcontext() if learner is None else learner.learning_meanwhile(decision)
            with learning:  # the previous action learned from while the arm executes this one
                result = self.env.step(decision.primitive)
            self.policy.observe_outcome(decision, result.outcome, result.observation.heightmaps,
                                        terminal=result.done)
            if self.learner is not None:
                self.learner.record(observation.heightmaps, decision, result.outcome,
                                    result.observation.heightmaps, terminal=result.done)
            trial.add(result.outcome)
            self.control.record_action()
            if result.outcome.primitive.kind == "grasp":
                self._grasp_results.append(result.outcome.success)
            rolling = sum(self._grasp_results) / len(self._grasp_results) if self._grasp_results else None
            self.bus.publish(OutcomeEvent(self.control.step_count, episode, result.outcome, rolling))
            observation = result.observation
            self._publish_observation(observation, episode)
            if self.progress is not None:
                self.progress(episode, self.control.step_count, result, trial)
            if result.done:
                trial.completed = result.completed
                trial.reason = result.done_reason
                break
            if trial.actions >= max_actions:
                trial.reason = f"{ACTION_LIMIT_REASON} ({max_actions})"
                break
        self.bus.publish(EpisodeEvent(episode, trial.completed, trial.actions, trial.reason))
        return trial

    def _publish_observation(self, observation: Any, episode: int) -> None:
        self.bus.publish(ObservationEvent(self.control.step_count, episode, observation.frame,
                                          observation.heightmaps, observation.camera_pose))

    def _publish_decision(self, decision: Decision, episode: int) -> None:
        self.bus.publish(DecisionEvent(self.control.step_count, episode, decision.primitive, decision.q_value,
                                       decision.q_maps, decision.masks, decision.epsilon, decision.explored))


# -- `twin run` ----------------------------------------------------------------------------------------

def print_progress(episode: int, step: int, result: StepResult, trial: TrialRecord) -> None:
    outcome = result.outcome
    x, y, z = outcome.primitive.position
    verdict = "refused" if outcome.refused else ("ok" if outcome.success else "fail")
    line = (f"episode {episode} action {trial.actions:3d} {outcome.primitive.kind:5s} "
            f"at ({x:+.3f}, {y:+.3f}, {z:+.3f}) phi {outcome.primitive.angle:5.2f}: {verdict}"
            f" reward {outcome.reward:.1f}")
    if outcome.refused:
        line += f" ({outcome.reason})"
    if result.done:
        line += f" -> episode ends: {result.done_reason}"
    print(line, flush=True)


@dataclass(frozen=True)
class RunSettings:
    """What `twin run` runs, sim or real alike (the commands layer fills it from the flags)."""

    policy: str = "learned"  # heuristic | learned
    checkpoint: str | None = None  # the learned policy's (None: the shipped model)
    cell: str | None = None  # the cell config TOML (None: the shipped twin/data/cell.toml)
    scenario: str = "static-medium"  # sim only: a name or a twin-arrangement/1 file
    episodes: int = 1
    seed: int = 0  # episode i uses seed + i


@dataclass
class SimRun:
    """A simulated cell ready to run: the loop, the scenario it draws from, and the sinks to close."""

    runner: Runner
    scenario: Any
    sinks: list[Sink]

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


def run_sim(settings: RunSettings, sinks: SinkStarter | None = None) -> dict:
    """`twin run --mode sim`: build the twin, run the episodes, close the sinks; returns the summary."""
    if settings.episodes < 1:
        raise TwinError(f"--episodes {settings.episodes}: expected at least 1")
    run = build_sim_run(settings, EventBus(), RunControl(), sinks)
    started = time.perf_counter()
    try:
        trials = run.runner.run(run.scenario, settings.episodes, settings.seed)
    finally:
        run.close()
    return run_summary(trials, started, "sim", settings, run.scenario.name)


def build_sim_run(settings: RunSettings, bus: EventBus, control: RunControl,
                  sinks: SinkStarter | None = None) -> SimRun:
    """The simulated cell that `twin run --mode sim` runs, its events published on `bus` and the
    `sinks` it is handed started on them; shared with benchmarks that drive the episodes themselves."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from twin.config import load_cell_config
    from twin.policies import make_policy
    from twin.scenarios import get_scenario
    from twin.sim.cell_env import sim_cell_env

    config = load_cell_config(settings.cell)
    scenario = get_scenario(settings.scenario, config.workspace.bounds)
    policy_options = {"checkpoint": settings.checkpoint} if settings.checkpoint else {}
    policy = make_policy(settings.policy, **policy_options)
    live, recording = (sinks.live, sinks.recording) if sinks is not None else (False, False)
    env = sim_cell_env(config, settings.seed, lambda world: publishing_arm(world, bus, live, recording))
    started = sinks.start(bus, control, env.world) if sinks is not None else []
    runner = Runner(env, policy, bus, control, progress=print_progress)
    return SimRun(runner, scenario, started)


def publishing_arm(world: SimWorld, bus: EventBus, live: bool, recording: bool) -> SimArm:
    """The sim arm, publishing joint states on `bus` only as fast as the sinks use them: a recording
    keeps RECORDED_STATE_HZ of simulated time, a live page redraws ~36 times a wall second. Unbounded,
    the sim (~20x real time) published ~1000 a wall second, ~0.1 ms of the loop's time each, most of
    them dropped in the sinks' process (recording only: +7 % wall per action). Without a live
    viewer they go in batches (nobody needs them before the motion ends): ~140 states an action
    cost the loop ~20 ms one event each."""
    from twin.sim.arm import SimArm

    if not (live or recording):
        return SimArm(world)
    return SimArm(world, on_state=bus.publish, state_rate_hz=RECORDED_STATE_HZ,
                  max_state_wall_hz=LIVE_STATE_HZ if live else None,
                  state_batch=1 if live else RECORDED_STATE_BATCH)


def run_summary(trials: list[TrialRecord], started: float, mode: str, settings: RunSettings,
                scenario: str, **extra: Any) -> dict:
    """What `twin run` reports at the end, sim and real alike: the task metrics, the run's settings
    and one row per trial (`extra` adds mode-specific figures)."""
    summary = summarize(trials).as_dict()
    summary.update(wall_s=time.perf_counter() - started, mode=mode, policy=settings.policy,
                   scenario=scenario, seed=settings.seed, episodes=len(trials),
                   per_trial=[{"n_objects": t.n_objects, "actions": t.actions, "grasps": t.grasps,
                               "successful_grasps": t.successful_grasps, "pushes": t.pushes,
                               "completed": t.completed, "reason": t.reason} for t in trials],
                   **extra)
    return summary


def print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary), flush=True)
        return
    print(f"{summary['scenario']} x {summary['episodes']} episodes (seed {summary['seed']}, "
          f"policy {summary['policy']}):")
    print(f"  completion        {100 * summary['completion']:5.1f} %  "
          f"({summary['completed_trials']}/{summary['trials']} trials cleared)")
    print(f"  grasp success     {100 * summary['grasp_success']:5.1f} %  "
          f"(+- {100 * summary['grasp_success_std']:.1f})")
    print(f"  action efficiency {100 * summary['action_efficiency']:5.1f} %  "
          f"(+- {100 * summary['action_efficiency_std']:.1f})")
    print(f"  actions {summary['actions']}  grasps {summary['grasps']}  pushes {summary['pushes']}  "
          f"refused {summary['refused']}")
    print(f"  wall {summary['wall_s']:.1f} s  simulated {summary['sim_s']:.1f} s", flush=True)
