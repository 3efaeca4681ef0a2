"""Labels, the loss at the executed pixel, prioritised replay, masked action choice, and a short
training run on an easy synthetic task that must learn which gripper angles work."""

import json
from dataclasses import dataclass

import numpy as np
import pytest
import torch

import twin.learning.agent as agent
from twin.config import load_cell_config
from twin.env import DONE_LEFT
from twin.learning.agent import choose
from twin.learning.config import LearningConfig
from twin.learning.labels import (
    bounded,
    executed_rotations,
    has_future,
    huber_at_pixels,
    masked_max,
    target_value,
)
from twin.learning.replay import PrioritisedReplay, Transition
from twin.learning.trainer import Trainer, TrainSettings
from twin.types import Heightmaps, Outcome

torch.set_num_threads(1)


def test_label_on_a_hand_computed_case():
    # Next state: best push Q 0.7 (inside its mask), best grasp Q 0.9 but only outside its mask,
    # 0.6 inside. y = r + gamma * max = 0.5 + 0.5 * 0.7 = 0.85.
    push = np.zeros((16, 8, 8))
    grasp = np.zeros((16, 8, 8))
    push[3, 2, 2] = 0.7
    grasp[5, 0, 0] = 0.9
    grasp[9, 4, 4] = 0.6
    masks = {"push": np.zeros((8, 8), bool), "grasp": np.zeros((8, 8), bool)}
    masks["push"][2, 2] = True
    masks["grasp"][4, 4] = True
    future = masked_max({"push": push, "grasp": grasp}, masks)
    assert future == pytest.approx(0.7)
    assert target_value(0.5, 0.5, future) == pytest.approx(0.85)
    assert target_value(1.0, 0.5, None) == 1.0
    assert has_future(success=True, terminal=False)
    assert not has_future(success=False, terminal=False)  # nothing changed: VPG gives no future
    assert not has_future(success=True, terminal=True)


def test_a_bounded_future_stays_within_what_any_future_is_worth():
    assert bounded(4.4, 0.5) == 2.0  # rewards <= 1 with gamma 0.5: no future is worth more than 2
    assert bounded(-0.3, 0.5) == 0.0  # rewards are never negative
    assert bounded(0.7, 0.5) == pytest.approx(0.7)
    assert bounded(12.0, 0.9) == pytest.approx(10.0)


def _bar_learner(**settings):
    """A learner, its policy and the bar scene's first heightmaps (fp32, seeded)."""
    from twin.learning.learner import Learner
    from twin.learning.network import PushGraspNet
    from twin.learning.observations import ObservationStore

    torch.manual_seed(0)
    config = LearningConfig(precision="fp32", **settings)
    policy = agent.LearnedPolicy(PushGraspNet(), config, np.random.default_rng(0))
    env = BarEnv()
    return Learner(policy, ObservationStore(None, env.workspace)), policy, env.reset("bar", 0).heightmaps


@pytest.mark.parametrize("bound_target", [False, True])
def test_bound_target_clips_only_the_bootstrapped_part_of_the_label(bound_target):
    learner, policy, heightmaps = _bar_learner(bound_target=bound_target, replay=False)
    decision = policy.decide(heightmaps)
    learner.record(heightmaps, decision, Outcome(decision.primitive, True, 0.5), heightmaps, terminal=False)
    pending = learner.pending
    learner.label_pending_with(4.4)
    assert pending.label == pytest.approx(1.5 if bound_target else 0.5 + 0.5 * 4.4)


@pytest.mark.parametrize("learn_while_acting", [False, True])
def test_a_failed_action_waits_for_the_next_decision_only_while_acting(learn_while_acting):
    learner, policy, heightmaps = _bar_learner(learn_while_acting=learn_while_acting)
    decision = policy.decide(heightmaps)
    learner.record(heightmaps, decision, Outcome(decision.primitive, False, 0.0), heightmaps, terminal=False)
    assert (learner.pending is not None) == learn_while_acting
    assert learner.updates == (0 if learn_while_acting else 1)
    learner.label_pending(policy.decide(heightmaps))
    assert learner.pending is None and learner.updates == 1
    assert learner.replay.transitions[0].label == 0.0  # no future: the label is the reward


def test_learning_meanwhile_gives_the_weights_of_learning_first():
    results = []
    for meanwhile in (False, True):
        learner, policy, heightmaps = _bar_learner(replay_batch=4, replay_updates=2)
        for step in range(4):
            decision = policy.decide(heightmaps)
            if meanwhile:
                with learner.learning_meanwhile(decision):
                    pass  # the arm would move here
            else:
                learner.label_pending(decision)
            learner.record(heightmaps, decision, Outcome(decision.primitive, step % 2 == 0, 0.5), heightmaps,
                           terminal=False)
        results.append(torch.cat([p.detach().flatten() for p in policy.net.parameters()]))
    assert learner.updates == 4
    torch.testing.assert_close(results[0], results[1], rtol=0, atol=0)


def test_an_error_while_acting_waits_for_the_learner_and_is_the_one_raised():
    learner, policy, heightmaps = _bar_learner()
    decision = policy.decide(heightmaps)
    learner.record(heightmaps, decision, Outcome(decision.primitive, True, 0.5), heightmaps, terminal=False)
    next_decision = policy.decide(heightmaps)
    with pytest.raises(RuntimeError, match="arm stopped"), learner.learning_meanwhile(next_decision):
        raise RuntimeError("arm stopped")
    assert learner.pending is None and learner.updates == 1  # the learning finished all the same


def test_grasp_trains_the_opposite_rotation_too():
    assert executed_rotations("grasp", 3, 16) == [3, 11]
    assert executed_rotations("grasp", 12, 16) == [12, 4]
    assert executed_rotations("push", 3, 16) == [3]


def test_loss_touches_only_the_executed_pixel():
    q = torch.rand(2, 32, 32, requires_grad=True)
    loss, predicted = huber_at_pixels(q, [(7, 19), (7, 19)], [1.0, 1.0])
    torch.testing.assert_close(predicted, q[:, 7, 19])
    (grad,) = torch.autograd.grad(loss, q)
    nonzero = torch.nonzero(grad)
    assert {tuple(i) for i in nonzero.tolist()} == {(0, 7, 19), (1, 7, 19)}
    # Huber: |error| < 1 -> gradient = error
    expected = (q[:, 7, 19] - 1.0).detach()
    torch.testing.assert_close(grad[:, 7, 19], expected)


def _transition(step, kind, success, predicted, label):
    return Transition(step=step, kind=kind, pixel=(1, 1), rotation=0, reward=float(success), success=success,
                      terminal=False, state_id=step, next_id=step + 1, predicted=predicted, label=label)


def test_replay_draws_the_opposite_outcome_of_the_same_primitive_biased_to_surprise():
    replay = PrioritisedReplay()
    for i in range(10):  # failed grasps with surprise i / 10
        replay.add(_transition(i, "grasp", False, predicted=i / 10, label=0.0))
    replay.add(_transition(10, "grasp", True, predicted=1.0, label=1.0))
    replay.add(_transition(11, "push", False, predicted=0.0, label=0.0))
    rng = np.random.default_rng(0)
    draws = [replay.sample("grasp", True, rng) for _ in range(2000)]
    assert all(t.kind == "grasp" and not t.success for t in draws)
    counts = np.bincount([t.step for t in draws], minlength=10)
    # power(2) on the ascending surprise rank: the upper half is drawn 3x as often as the lower half
    assert counts[5:].sum() > 2.5 * counts[:5].sum()
    assert counts[8] > 4 * counts[1]
    assert replay.sample("push", False, rng) is None  # no successful push yet


def test_balanced_replay_draws_every_primitive_and_outcome_alike():
    replay = PrioritisedReplay()
    for i in range(40):  # mostly failed grasps, as early in training
        replay.add(_transition(i, "grasp", False, predicted=0.1, label=0.0))
    replay.add(_transition(40, "grasp", True, predicted=0.2, label=1.0))
    for i in range(41, 45):
        replay.add(_transition(i, "push", i % 2 == 0, predicted=0.0, label=0.5 * (i % 2 == 0)))
    replay.add(_transition(45, "push", True, predicted=0.0, label=None))  # still waiting for its label
    draws = replay.sample_balanced(4000, np.random.default_rng(0))
    groups = np.array([[t.kind == "grasp", t.success] for t in draws], dtype=int)
    counts = np.bincount(groups[:, 0] * 2 + groups[:, 1], minlength=4)
    assert counts.min() > 900 and counts.max() < 1100, counts  # a quarter each, the lone success too
    assert all(t.label is not None for t in draws)


def test_a_minibatch_step_is_the_mean_of_its_samples_steps(tmp_path):
    """One optimiser step on two samples at their own pixels and rotations moves the weights as the
    mean of the two samples' losses would (plain SGD, so the step is the gradient)."""
    from twin.learning.agent import LearnedPolicy
    from twin.learning.learner import Learner
    from twin.learning.observations import ObservationStore

    env = BarEnv()
    config = LearningConfig(mask="binary", lr=0.1, momentum=0.0, weight_decay=0.0, precision="fp32")

    def learner_with_two_states():
        torch.manual_seed(0)
        policy = LearnedPolicy(config.make_network(), config, np.random.default_rng(0))
        learner = Learner(policy, ObservationStore(None, env.workspace))
        for obs_id, seed in enumerate((1, 2)):
            learner.store.put(obs_id, env.reset("bar", seed).heightmaps)
        return learner

    samples = [Transition(0, "grasp", (30, 20), 3, 1.0, True, False, 0, 0, 0.0, 1.0),
               Transition(1, "grasp", (12, 40), 9, 0.0, False, False, 1, 1, 0.0, 0.0)]
    together = learner_with_two_states()
    together.backprop(samples, [1.0, 0.0])
    apart = learner_with_two_states()
    start = [p.detach().clone() for p in apart.net.parameters()]
    steps = []
    for sample, label in zip(samples, [1.0, 0.0], strict=True):
        apart.backprop([sample], [label])
        steps.append([p.detach() - s for p, s in zip(apart.net.parameters(), start, strict=True)])
        with torch.no_grad():
            for p, s in zip(apart.net.parameters(), start, strict=True):
                p.copy_(s)
    for moved, first, second, s in zip(together.net.parameters(), *steps, start, strict=True):
        torch.testing.assert_close(moved.detach() - s, (first + second) / 2, atol=1e-6, rtol=1e-4)


def test_a_masked_out_pixel_is_never_chosen():
    rng = np.random.default_rng(3)
    q = {"push": rng.random((16, 20, 20)), "grasp": rng.random((16, 20, 20))}
    q["grasp"][:, 0, 0] = 10.0  # the global best, but masked out
    masks = {"push": np.zeros((20, 20), bool), "grasp": np.zeros((20, 20), bool)}
    masks["push"][5:7, 5:7] = True
    masks["grasp"][10, 12] = True
    masks["grasp"][3, 15] = True
    for explore in (None, "push", "grasp"):
        kind, _, rotation, row, col = choose(q, masks, explore)
        assert masks[kind][row, col]
    kind, value, rotation, row, col = choose(q, masks, "grasp")
    assert value == q["grasp"][:, [10, 3], [12, 15]].max()


# -- a short run on an easy scene -------------------------------------------------------------
SIZE = 64
GOOD_BINS = {3, 4, 5, 11, 12, 13}  # jaws closing across a bar that lies along x


@dataclass
class _Obs:
    heightmaps: Heightmaps


@dataclass
class _Result:
    outcome: Outcome
    observation: _Obs
    done: bool
    done_reason: str


class BarEnv:
    """One 24 x 8 px bar along x at a random place; a grasp succeeds only on the bar with the jaws
    closing across it. Synthetic on purpose: only the angle decides, so success is not luck."""

    def __init__(self) -> None:
        self.workspace = load_cell_config().workspace.bounds

    def _heightmaps(self, bar: bool) -> Heightmaps:
        depth = np.zeros((SIZE, SIZE), np.float32)
        color = np.zeros((SIZE, SIZE, 3), np.uint8)
        if bar:
            r, c = self.centre
            depth[r - 4:r + 4, c - 12:c + 12] = 0.02
            color[r - 4:r + 4, c - 12:c + 12] = (200, 60, 40)
        return Heightmaps(color, depth, self.workspace)

    def reset(self, scenario: str, seed: int) -> _Obs:
        rng = np.random.default_rng(seed)
        self.centre = (int(rng.integers(14, SIZE - 14)), int(rng.integers(18, SIZE - 18)))
        self.actions = 0
        self.current = _Obs(self._heightmaps(True))
        return self.current

    def step(self, primitive) -> _Result:
        self.actions += 1
        on_bar = self.current.heightmaps.depth[primitive.pixel] > 0
        success = primitive.kind == "grasp" and bool(on_bar) and primitive.rotation in GOOD_BINS
        done = success or self.actions >= 10
        observation = _Obs(self._heightmaps(False)) if success else self.current
        outcome = Outcome(primitive=primitive, success=success, reward=float(success))
        return _Result(outcome, observation, done, "empty" if success else "")


class SweepEnv(BarEnv):
    """Every push changes the scene (VPG's push success) and sweeps the bar off the table."""

    def step(self, primitive) -> _Result:
        if primitive.kind == "grasp":
            return _Result(Outcome(primitive=primitive, success=False, reward=0.0), self.current, False, "")
        outcome = Outcome(primitive=primitive, success=True, reward=0.5)
        return _Result(outcome, _Obs(self._heightmaps(False)), True, DONE_LEFT)


@pytest.mark.parametrize("lost_object_fails", [False, True])
def test_a_push_that_loses_an_object_earns_nothing_only_with_lost_object_fails(tmp_path, lost_object_fails):
    config = LearningConfig(mask="binary", precision="fp32", epsilon=1.0, lost_object_fails=lost_object_fails)
    settings = TrainSettings("bar", 12, 0, curve_every=1000)
    trainer = Trainer.new(tmp_path, lambda settings: SweepEnv(), settings, config)
    trainer.run(progress=False)
    rows = [json.loads(line) for line in (tmp_path / "transitions.jsonl").read_text().splitlines()]
    pushes = [row for row in rows if row["kind"] == "push"]
    assert pushes and all(row["success"] and row["done_reason"] == DONE_LEFT for row in pushes)
    assert {row["reward"] for row in pushes} == ({0.0} if lost_object_fails else {0.5})
    learned = {t.label for t in trainer.learner.replay.transitions if t.kind == "push"}  # terminal: label = r
    assert learned == ({0.0} if lost_object_fails else {0.5})


@pytest.fixture
def object_pixel_masks(monkeypatch):
    """Binary masks (object pixels) computed here so the test does not depend on twin.perception."""

    def masks(heightmaps, mask):
        objects = heightmaps.depth > 0
        if not objects.any():
            objects = np.ones_like(objects)
        return {"grasp": objects, "push": objects.copy()}

    monkeypatch.setattr(agent, "action_masks", masks)


def test_short_run_learns_that_grasps_across_the_bar_succeed(tmp_path, object_pixel_masks):
    config = LearningConfig(mask="binary", optimiser="adam", lr=1e-3, precision="fp32")
    trainer = Trainer.new(tmp_path, lambda settings: BarEnv(), TrainSettings("bar", 150, 0, curve_every=1000),
                          config)
    summary = trainer.run(progress=False)
    assert summary["steps"] == 150
    env = BarEnv()
    margins, best_is_good = [], []
    for seed in range(100, 108):  # unseen bar positions
        observation = env.reset("bar", seed)
        q = trainer.policy.q_maps(observation.heightmaps)["grasp"]
        r, c = env.centre
        good = [q[k, r, c] for k in GOOD_BINS]
        bad = [q[k, r, c] for k in range(16) if k not in GOOD_BINS]
        margins.append(np.mean(good) - np.mean(bad))
        best_is_good.append(int(np.argmax(q[:, r, c])) in GOOD_BINS)
    assert min(margins) > 0.1, margins
    assert sum(best_is_good) >= 7, best_is_good
    rows = (tmp_path / "transitions.jsonl").read_text().splitlines()
    assert len(rows) == 150
    assert (tmp_path / "learning_curve.png").stat().st_size > 1000


def test_greedy_policy_with_avoid_repeats_never_repeats_a_failed_action(object_pixel_masks):
    from twin.learning.agent import LearnedPolicy
    from twin.learning.network import PushGraspNet

    torch.manual_seed(0)
    env = BarEnv()
    observation = env.reset("bar", 5)
    policy = LearnedPolicy(PushGraspNet(), LearningConfig(precision="fp32"), np.random.default_rng(0),
                           epsilon=0.0, avoid_repeats=True)
    tried = []
    for _ in range(6):
        decision = policy.decide(observation.heightmaps)
        p = decision.primitive
        assert observation.heightmaps.depth[p.pixel] > 0  # still inside the mask
        tried.append((p.kind, p.rotation % 8, p.pixel))
        failed = Outcome(primitive=p, success=False, reward=0.0)
        policy.observe_outcome(decision, failed, observation.heightmaps)
    assert len(set(tried)) == len(tried)
    # without the option, the same state gives the same action every time
    plain = LearnedPolicy(policy.net, policy.config, np.random.default_rng(0), epsilon=0.0)
    first = plain.decide(observation.heightmaps).primitive
    plain.observe_outcome(plain.decide(observation.heightmaps), Outcome(first, False, 0.0),
                          observation.heightmaps)
    assert plain.decide(observation.heightmaps).primitive == first


def test_avoid_repeats_gives_up_grasping_a_spot_after_three_failures(object_pixel_masks, monkeypatch):
    from twin.learning.agent import GIVE_UP_AFTER, LearnedPolicy
    from twin.learning.network import PushGraspNet

    env = BarEnv()
    observation = env.reset("bar", 2)
    row, col = env.centre
    q_grasp = np.zeros((16, SIZE, SIZE))
    q_grasp[:, row, col] = 1.0 + 0.01 * np.arange(16)  # every rotation at the bar's centre looks best
    q_maps = {"grasp": q_grasp, "push": np.full((16, SIZE, SIZE), 0.5)}
    policy = LearnedPolicy(PushGraspNet(), LearningConfig(precision="fp32"), np.random.default_rng(0),
                           epsilon=0.0, avoid_repeats=True)
    monkeypatch.setattr(policy, "q_maps", lambda heightmaps: q_maps)
    kinds = []
    for _ in range(GIVE_UP_AFTER + 1):
        decision = policy.decide(observation.heightmaps)
        kinds.append((decision.primitive.kind, decision.primitive.pixel))
        policy.observe_outcome(decision, Outcome(decision.primitive, False, 0.0), observation.heightmaps)
    assert kinds[:GIVE_UP_AFTER] == [("grasp", (row, col))] * GIVE_UP_AFTER  # other rotations first
    assert kinds[GIVE_UP_AFTER][0] == "push"  # then the spot is given up: 10 rotations were left
    moved = policy.decide(observation.heightmaps)
    policy.observe_outcome(moved, Outcome(moved.primitive, True, 0.5), observation.heightmaps)
    assert policy.decide(observation.heightmaps).primitive.pixel == (row, col)  # a success: try again


def test_max_pushes_forces_a_grasp_after_that_many_pushes(object_pixel_masks, monkeypatch):
    from twin.learning.agent import LearnedPolicy
    from twin.learning.network import PushGraspNet

    env = BarEnv()
    observation = env.reset("bar", 2)
    policy = LearnedPolicy(PushGraspNet(), LearningConfig(precision="fp32"), np.random.default_rng(0),
                           epsilon=0.0, max_pushes=2)
    pushes_first = {"push": np.ones((16, SIZE, SIZE)), "grasp": np.zeros((16, SIZE, SIZE))}
    monkeypatch.setattr(policy, "q_maps", lambda heightmaps: pushes_first)
    kinds = []
    for _ in range(6):
        decision = policy.decide(observation.heightmaps)
        kinds.append(decision.primitive.kind)
        moved = Outcome(primitive=decision.primitive, success=True, reward=0.5)
        policy.observe_outcome(decision, moved, observation.heightmaps)
    assert kinds == ["push", "push", "grasp", "push", "push", "grasp"]


@pytest.mark.parametrize("keep_in", [False, True])
def test_keep_in_in_training_takes_no_push_whose_reach_leaves(object_pixel_masks, monkeypatch, keep_in):
    from twin.learning.agent import push_stays_inside
    from twin.learning.network import PushGraspNet
    from twin.learning.trainer import training_policy

    config = LearningConfig(precision="fp32", keep_in=keep_in, epsilon=0.0)
    policy = training_policy(PushGraspNet(), config, 0)
    heightmaps = BarEnv().reset("bar", 1).heightmaps
    inside = push_stays_inside(heightmaps.depth.shape, heightmaps.resolution, 16)
    towards_the_edge = np.where(inside, 0.0, 1.0)  # Q highest exactly where the reach leaves
    q = {"push": towards_the_edge, "grasp": np.full_like(towards_the_edge, -1.0)}
    monkeypatch.setattr(policy, "q_maps", lambda heightmaps: q)
    push = policy.decide(heightmaps).primitive
    assert push.kind == "push"
    assert inside[push.rotation, push.pixel[0], push.pixel[1]] == keep_in


def test_push_reach_must_stay_inside_the_workspace():
    from twin.learning.agent import push_stays_inside

    resolution = 0.30 / 224  # 12 cm reach = 90 px
    inside = push_stays_inside((224, 224), resolution, 16)
    assert inside[0, 100, 100] and not inside[0, 100, 140]  # +x (bin 0) from col 140 leaves
    assert inside[8, 100, 140] and not inside[8, 100, 80]  # -x (bin 8) from col 80 leaves
    assert not inside[4, 200, 100] and inside[12, 200, 100]  # +y (bin 4) towards row 224 leaves


def test_clear_jaws_grasps_only_where_the_open_jaws_land_on_nothing(monkeypatch):
    """A 40 x 20 mm block, Q highest for closing along its long side (a plate would land on it):
    with clear_jaws the policy closes across it instead, exploring or greedy; without, it does not."""
    from twin.learning.agent import LearnedPolicy
    from twin.learning.network import PushGraspNet

    size, centre = 224, (112, 112)
    resolution = 0.30 / size
    depth = np.zeros((size, size), np.float32)
    depth[112 - 7:112 + 7, 112 - 15:112 + 15] = 0.02  # ~40 mm along x, ~19 mm along y
    heightmaps = Heightmaps(np.zeros((size, size, 3), np.uint8), depth, load_cell_config().workspace.bounds)
    assert heightmaps.resolution == pytest.approx(resolution)
    only_centre = np.zeros((size, size), bool)
    only_centre[centre] = True
    monkeypatch.setattr(agent, "action_masks", lambda h, mask: {"grasp": only_centre, "push": ~only_centre})
    along_first = {"grasp": np.zeros((16, size, size)), "push": np.full((16, size, size), -1.0)}
    along_first["grasp"][[0, 8]] = 1.0  # closing along x: onto the block's ends
    chosen = {}
    for clear_jaws, keep_in in [(False, False), (True, False), (True, True)]:  # training, and greedy use
        config = LearningConfig(precision="fp32", clear_jaws=clear_jaws)
        policy = LearnedPolicy(PushGraspNet(), config, np.random.default_rng(0), epsilon=0.5, keep_in=keep_in)
        monkeypatch.setattr(policy, "q_maps", lambda h: along_first)
        decisions = [policy.decide(heightmaps) for _ in range(20)]
        chosen[clear_jaws, keep_in] = {d.primitive.rotation for d in decisions if d.primitive.kind == "grasp"}
    assert chosen[False, False] and chosen[False, False] <= {0, 8}
    for keep_in in (False, True):
        assert chosen[True, keep_in] and chosen[True, keep_in].isdisjoint({0, 1, 7, 8, 9, 15}), keep_in
