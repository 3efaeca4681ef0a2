"""twin.gym: the registered env passes Gymnasium's checker, a seeded rollout repeats exactly, and the
heuristic policy clears a scene through it exactly as it does in `twin run`'s loop."""

from __future__ import annotations

import os
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

os.environ.setdefault("MUJOCO_GL", "egl")

import twin.gym  # noqa: E402
from twin.env import DONE_EMPTY, GRASP_REWARD, PUSH_REWARD  # noqa: E402
from twin.gym.agent import PolicyAgent  # noqa: E402
from twin.policies import make_policy  # noqa: E402
from twin.runtime import Runner  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = gymnasium.make(twin.gym.ENV_ID, scenario="static-easy", render_mode="rgb_array")
    yield env
    env.close()


def test_the_env_passes_gymnasiums_checker_without_a_warning(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)


def _rollout(env, seed: int, actions: list[np.ndarray]) -> list:
    observation, info = env.reset(seed=seed)
    steps = [(observation, info)]
    for action in actions:
        steps.append(env.step(action))
    return steps


def test_a_seeded_rollout_repeats_exactly(env):
    env.action_space.seed(5)
    actions = [env.action_space.sample() for _ in range(3)]
    first, second = _rollout(env, 11, actions), _rollout(env, 11, actions)
    for a, b in zip(first, second, strict=True):
        observation_a, observation_b = a[0], b[0]
        assert np.array_equal(observation_a["color"], observation_b["color"])
        assert np.array_equal(observation_a["depth"], observation_b["depth"])
        assert a[1:] == b[1:]  # reward, terminated, truncated, info (reset: info)


def test_the_heuristic_policy_clears_a_scene_through_the_env_as_in_twin_run(env):
    agent = PolicyAgent(make_policy("heuristic"), env.unwrapped.workspace)
    observation, _ = env.reset(seed=100, options={"scenario": "static-easy"})
    rewards, terminated, truncated = [], False, False
    while not (terminated or truncated):
        action = agent.act(observation)
        observation, reward, terminated, truncated, info = env.step(action)
        agent.observe(reward, observation, terminated, truncated, info)
        rewards.append(reward)
    assert terminated and info["done_reason"] == DONE_EMPTY and info["objects_left"] == 0

    trial = Runner(env.unwrapped.cell, make_policy("heuristic")).run_episode("static-easy", 100)
    earned = trial.successful_grasps * GRASP_REWARD + trial.successful_pushes * PUSH_REWARD
    assert trial.completed and (trial.actions, earned) == (len(rewards), sum(rewards))
