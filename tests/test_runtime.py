"""RunControl steers the loop, the Runner publishes events in order, metrics aggregate as VPG does,
and `twin run --mode sim` runs a real episode and prints its summary."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest

from twin.cli import main
from twin.env import DONE_EMPTY, StepResult
from twin.events import (
    RECORDED_STATE_HZ,
    DecisionEvent,
    EpisodeEvent,
    EventBus,
    JointStateColumns,
    JointStateEvent,
    ObservationEvent,
    OutcomeEvent,
    Subscription,
)
from twin.metrics import TrialRecord, summarize
from twin.policies import Decision
from twin.runtime import LIVE_STATE_HZ, RECORDED_STATE_BATCH, RunControl, Runner, publishing_arm
from twin.types import Heightmaps, Outcome, Primitive, RGBDFrame, Workspace

# -- RunControl ---------------------------------------------------------------------------------------


def test_pause_single_step_resume_stop():
    control = RunControl()
    assert control.wait_turn(timeout=0.01)
    control.pause()
    assert control.is_paused and not control.wait_turn(timeout=0.02)
    control.single_step()
    assert control.wait_turn(timeout=0.01)
    assert not control.wait_turn(timeout=0.02)  # exactly one step was granted
    control.resume()
    assert control.wait_turn(timeout=0.01)
    control.request_stop()
    assert not control.wait_turn(timeout=None)  # a stop never blocks


def test_actions_per_second_measures_the_recent_rate():
    control = RunControl()
    assert control.actions_per_second == 0.0
    for _ in range(5):
        control.record_action()
        time.sleep(0.02)
    assert control.step_count == 5
    assert 15 < control.actions_per_second < 60


# -- Runner with a scripted env and policy ---------------------------------------------------------------

WORKSPACE = Workspace(-0.15, 0.15, 0.27, 0.57, -0.375, 0.10)


@dataclass
class _Observation:
    frame: RGBDFrame
    heightmaps: Heightmaps
    camera_pose: np.ndarray


def _observation() -> _Observation:
    frame = RGBDFrame(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.float32), None, 0.0)
    heightmaps = Heightmaps(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8), np.float32), WORKSPACE)
    return _Observation(frame, heightmaps, np.eye(4))


class _ScriptedEnv:
    """Grasps succeed on every second try; the table is clear after `objects` successes."""

    def __init__(self, objects: int) -> None:
        self.objects = objects
        self.n_objects = 0

    def reset(self, scenario, seed):
        self.n_objects, self.left, self.tries = self.objects, self.objects, 0
        return _observation()

    def step(self, primitive):
        self.tries += 1
        success = self.tries % 2 == 0
        self.left -= int(success)
        outcome = Outcome(primitive, success, 1.0 if success else 0.0, sim_time=2.0)
        return StepResult(outcome, _observation(), self.left == 0, DONE_EMPTY if self.left == 0 else "")


class _FixedPolicy:
    def __init__(self) -> None:
        self.told = 0

    def decide(self, heightmaps):
        return Decision(Primitive("grasp", (0.0, 0.42, -0.35), 0.0, (4, 4), 0), 0.7)

    def observe_outcome(self, decision, outcome, next_heightmaps, terminal=False):
        self.told += 1


def test_runner_publishes_every_event_in_order_and_counts_the_trial():
    bus = EventBus()
    events = bus.subscribe(maxsize=1000)
    policy = _FixedPolicy()
    trials = Runner(_ScriptedEnv(objects=2), policy, bus).run("any", episodes=2, seed=7)
    assert [t.actions for t in trials] == [4, 4] and all(t.completed for t in trials)
    assert trials[0].successful_grasps == 2 and trials[0].sim_s == pytest.approx(8.0)
    assert policy.told == 8
    kinds = []
    while (event := events.get(timeout=0.01)) is not None:
        kinds.append(type(event))
    one_episode = [ObservationEvent] + [DecisionEvent, OutcomeEvent, ObservationEvent] * 4 + [EpisodeEvent]
    assert kinds == one_episode * 2


def test_runner_waits_while_paused_and_ends_on_stop():
    control = RunControl()
    control.pause()
    runner = Runner(_ScriptedEnv(objects=100), _FixedPolicy(), control=control)
    result: list[TrialRecord] = []
    thread = threading.Thread(target=lambda: result.extend(runner.run("any", 1, 0)))
    thread.start()
    time.sleep(0.1)
    assert control.step_count == 0  # paused: nothing ran
    control.single_step()
    deadline = time.monotonic() + 2
    while control.step_count < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert control.step_count == 1
    control.request_stop()
    thread.join(timeout=2)
    assert not thread.is_alive()
    assert result[0].reason == "stopped" and result[0].actions == 1


def test_runner_ends_a_trial_that_never_finishes():
    class Hopeless(_ScriptedEnv):
        def step(self, primitive):  # pushes that always 'change' the scene, never clear it
            outcome = Outcome(primitive, True, 0.5)
            return StepResult(outcome, _observation(), False, "")

    trial = Runner(Hopeless(objects=3), _FixedPolicy()).run("any", 1, 0)[0]
    assert trial.actions == 3 * 3 + 10 and not trial.completed and "action limit" in trial.reason
    short = Runner(Hopeless(objects=3), _FixedPolicy(), max_actions=6).run("any", 1, 0)[0]
    assert short.actions == 6 and "action limit (6)" in short.reason


# -- metrics -------------------------------------------------------------------------------------------


def _trial(n, grasps, successes, pushes, completed):
    return TrialRecord(n_objects=n, actions=grasps + pushes, grasps=grasps, successful_grasps=successes,
                       pushes=pushes, completed=completed)


def test_summary_follows_vpg_evaluate():
    trials = [
        _trial(4, grasps=4, successes=4, pushes=0, completed=True),  # 100 % grasps, efficiency 1
        _trial(4, grasps=8, successes=4, pushes=2, completed=True),  # 50 %, efficiency 0.4
        _trial(4, grasps=10, successes=1, pushes=0, completed=False),  # ignored but for completion
    ]
    summary = summarize(trials)
    assert summary.completion == pytest.approx(2 / 3)
    assert summary.grasp_success == pytest.approx(0.75)
    assert summary.grasp_success_std == pytest.approx(0.25)
    assert summary.action_efficiency == pytest.approx(0.7)
    assert summary.actions == 24 and summary.grasps == 22 and summary.pushes == 2


def test_summary_without_completed_trials_reports_grasping_and_zero_efficiency():
    summary = summarize([_trial(4, grasps=4, successes=1, pushes=6, completed=False),
                         _trial(4, grasps=0, successes=0, pushes=10, completed=False)])
    assert summary.completion == 0.0
    assert summary.grasp_success == pytest.approx(0.25)  # the trial without grasps does not count
    assert summary.action_efficiency == 0.0


# -- twin run --------------------------------------------------------------------------------------------


def test_twin_run_sim_prints_progress_and_a_json_summary(capsys):
    code = main(["run", "--mode", "sim", "--policy", "heuristic", "--scenario", "static-easy",
                 "--episodes", "1", "--seed", "0", "--json"])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(lines[-1])
    progress = [line for line in lines[:-1] if line.startswith("episode 0 action")]
    assert len(progress) == summary["actions"] >= 4
    for key in ("completion", "grasp_success", "action_efficiency"):
        assert 0.0 <= summary[key] <= 1.0
    assert summary["actions"] == summary["grasps"] + summary["pushes"]
    assert summary["wall_s"] > 0 and summary["sim_s"] > summary["actions"]
    assert summary["scenario"] == "static-easy" and summary["episodes"] == 1
    if summary["completion"] == 1.0:
        assert summary["action_efficiency"] == pytest.approx(4 / summary["actions"])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "static-impossible"], "static-impossible"),
        (["--episodes", "0"], "argument --episodes: expected an integer >= 1, got '0'"),
        (["--policy", "clairvoyant"], "argument --policy: invalid choice: 'clairvoyant'"),
    ],
)
def test_twin_run_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    assert main(["run", "--mode", "sim", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("twin run: error:") and message in err[0]


def test_any_episode_of_a_run_replays_alone(capsys):
    """Episode i of `--seed S` is episode 0 of `--seed S+i`: scene, noise and outcome alike."""
    base = ["run", "--mode", "sim", "--policy", "heuristic", "--scenario", "static-easy", "--json"]
    assert main([*base, "--episodes", "2", "--seed", "3"]) == 0
    both = capsys.readouterr().out.strip().splitlines()
    assert main([*base, "--episodes", "1", "--seed", "4"]) == 0
    alone = capsys.readouterr().out.strip().splitlines()
    # the action lines carry each primitive's position, read from the (noisy) heightmap
    second = [line.split(":", 1)[0][len("episode 1"):] for line in both if line.startswith("episode 1 ")]
    first = [line.split(":", 1)[0][len("episode 0"):] for line in alone if line.startswith("episode 0 ")]
    assert second and second == first
    assert json.loads(both[-1])["per_trial"][1] == json.loads(alone[-1])["per_trial"][0]


# -- joint states for the sinks ---------------------------------------------------------------------------

class _WallClockedSubscription(Subscription):
    """Keeps every joint state with the wall-clock time it was published at (a batch's states at
    the batch's), and counts the events they came in."""

    def __init__(self) -> None:
        super().__init__(maxsize=1)
        self.states: list[tuple[float, JointStateEvent]] = []
        self.events = 0

    def offer(self, event) -> None:
        self.events += 1
        now = time.monotonic()
        self.states.extend((now, state) for state in (event.unpack() if isinstance(event, JointStateColumns)
                                                      else [event]))


def _swing_arm(arm, duration_s: float) -> None:
    start = arm.joint_positions()
    times = np.linspace(0.0, duration_s, 40)
    delta = np.radians([-40.0, 10.0, -10.0, 20.0, 10.0, 60.0])
    arm.follow_trajectory(times, start + np.outer(times / duration_s, delta))


@pytest.mark.parametrize("live", [False, True])
def test_the_arm_publishes_joint_states_only_as_fast_as_the_sinks_use_them(live):
    """Recording only: one state per 1/RECORDED_STATE_HZ of simulated time, none dropped by the
    recorder (at 50 Hz it kept every other one), in batches: one event per motion command. A live
    viewer open: one event per state, at most LIVE_STATE_HZ a wall second, however fast the sim
    runs. Neither: the arm publishes nothing."""
    from twin.config import load_cell_config
    from twin.sim.world import SimWorld

    world = SimWorld(load_cell_config())
    bus = EventBus()
    subscription = bus.attach(_WallClockedSubscription())
    _swing_arm(publishing_arm(world, bus, live=False, recording=False), 2.0)
    assert subscription.states == []

    arm = publishing_arm(world, bus, live=live, recording=True)
    started = time.monotonic()
    duration_s = 2.0
    _swing_arm(arm, duration_s)
    while live and time.monotonic() - started < 0.5:  # long enough in wall time for many states
        _swing_arm(arm, duration_s)
    elapsed = time.monotonic() - started
    walls = np.array([wall for wall, _ in subscription.states])
    sim_times = np.array([state.time for _, state in subscription.states])
    period, step = 1.0 / RECORDED_STATE_HZ, world.model.opt.timestep
    assert np.all(np.diff(sim_times) >= period - 1e-9)  # the recorder keeps every one
    if live:
        # (the gaps as seen here, not at the arm's gate: a state delayed on its way shortens the next)
        assert np.median(np.diff(walls)) >= 1.0 / LIVE_STATE_HZ - 1e-3
        assert 10 <= len(walls) <= LIVE_STATE_HZ * elapsed + 1
        assert subscription.events == len(walls)
    else:
        assert np.all(np.diff(sim_times) <= period + step + 1e-9)  # and every period gets one
        assert len(sim_times) >= duration_s * RECORDED_STATE_HZ * 0.9
        assert subscription.events == int(np.ceil(len(sim_times) / RECORDED_STATE_BATCH))  # one motion
