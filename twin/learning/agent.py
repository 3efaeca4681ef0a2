"""LearnedPolicy: the Q-networks as a twin.policies.Policy, registered as "learned".

decide(): Q-maps for both primitives at all rotations (one batch each), masks from
twin.perception.masks, epsilon-greedy over the primitive type (VPG: with probability epsilon the
primitive is random), then the argmax pixel and rotation of that primitive's Q under its mask. A
masked-out pixel is never chosen. The policy does not learn: a twin.learning.learner.Learner is
given its decisions and outcomes by the loop that owns both (`twin train`, `twin run --train`).

`avoid_repeats` (an improvement; in training only where the config asks it, so the paper's loop is
unchanged): a greedy policy that does not learn would repeat a failed action forever on an
unchanged scene, and one that learns slowly repeats it until its Q has sunk; with this option an
action that failed is excluded (its rotation and, for grasps, the symmetric one, within
REPEAT_RADIUS_PX of its pixel) until an action succeeds; after GIVE_UP_AFTER failed grasps there, no
rotation is tried there (a neighbour blocking the one rotation that would work kept a replayed
evaluation trial grasping the same lying cylinder until it ended; a push changes the scene).
`max_pushes` (also an improvement for greedy use): a push that moves something earns
0.5 + gamma * V(s') ~ the value of the grasp it makes possible, so a greedy policy can shuffle an
object back and forth for ever; after this many pushes in a row the next action is a grasp.
`keep_in` (same spirit): no push whose reach (the 5 cm stroke plus PUSH_OBJECT_MARGIN for the
object in front of the jaws) ends outside the workspace, since the object it drives would leave it
and end the trial.

`clear_jaws` (config; an improvement on the paper's masks, off by default): grasps only at the
rotations whose open jaws come down on nothing (twin.perception.jaws), in exploration, in the greedy
choice and in the label's max over the next state. The centre mask says where an object is; this
says from which sides the gripper can take it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from twin import DATA_DIR
from twin.errors import ConfigError
from twin.learning.config import LearningConfig
from twin.learning.device import autocast, pick_device, prepare_model
from twin.learning.labels import executed_rotations
from twin.learning.network import PRIMITIVES, PushGraspNet
from twin.policies import register_policy
from twin.policies.base import Decision
from twin.types import Heightmaps, Outcome, Primitive

DEFAULT_MODEL = DATA_DIR / "models" / "default" / "checkpoint.pt"
REPEAT_RADIUS_PX = 3
GIVE_UP_AFTER = 3  # failed grasps within REPEAT_RADIUS_PX of a pixel before it is given up
PUSH_OBJECT_MARGIN = 0.07  # m beyond the stroke: ring offset (3.2 cm) + object (<= 4 cm) - slack


def push_stays_inside(shape: tuple[int, int], resolution: float, num_rotations: int) -> np.ndarray:
    """(R, H, W) bool: a push from this pixel along bin k's angle keeps its reach in the workspace."""
    from twin.motion import DEFAULT_PARAMS

    reach_px = (DEFAULT_PARAMS.push_length + PUSH_OBJECT_MARGIN) / resolution
    angles = 2 * np.pi * np.arange(num_rotations) / num_rotations
    rows, cols = np.indices(shape)
    end_rows = rows[None] + reach_px * np.sin(angles)[:, None, None]
    end_cols = cols[None] + reach_px * np.cos(angles)[:, None, None]
    return (end_rows >= 0) & (end_rows < shape[0]) & (end_cols >= 0) & (end_cols < shape[1])


def action_masks(heightmaps: Heightmaps, mask: str) -> dict[str, np.ndarray]:
    """Where each primitive may act: the paper's masks (twin.perception.masks); an empty mask falls
    back to the whole map so the policy can always act."""
    if mask == "none":  # VPG: every pixel
        everywhere = np.ones(heightmaps.depth.shape, dtype=bool)
        return {"grasp": everywhere, "push": everywhere.copy()}
    from twin.perception.masks import grasp_mask, push_mask

    masks = {"grasp": grasp_mask(heightmaps.depth, kind=mask, color_hm=heightmaps.color),
             "push": push_mask(heightmaps.depth, kind=mask, resolution=heightmaps.resolution)}
    for kind, allowed in masks.items():
        if not allowed.any():
            masks[kind] = np.ones_like(allowed)
    return masks


def best_action(q: np.ndarray, allowed: np.ndarray) -> tuple[float, int, int, int]:
    """(Q, rotation, row, col) of the highest Q over all rotations at allowed pixels."""
    masked = np.where(allowed[None], q, -np.inf)
    rotation, row, col = np.unravel_index(int(np.argmax(masked)), masked.shape)
    return float(masked[rotation, row, col]), int(rotation), int(row), int(col)


def choose(q_maps: dict[str, np.ndarray], masks: dict[str, np.ndarray],
           explore_kind: str | None) -> tuple[str, float, int, int, int]:
    """The primitive (random when explore_kind is given, else the best) and its masked argmax."""
    best = {kind: best_action(q_maps[kind], masks[kind]) for kind in PRIMITIVES}
    kind = explore_kind or max(PRIMITIVES, key=lambda k: best[k][0])
    return (kind, *best[kind])


class LearnedPolicy:
    """Heightmaps -> masked Q-maps -> primitive; optionally learning from each outcome."""

    def __init__(self, net: PushGraspNet, config: LearningConfig, rng: np.random.Generator,
                 device: torch.device | None = None, epsilon: float | None = None,
                 avoid_repeats: bool = False, max_pushes: int | None = None, keep_in: bool = False) -> None:
        self.config = config
        self.device = device or pick_device()
        self.net = prepare_model(net, self.device, config.precision)
        self.rng = rng
        self.epsilon = config.epsilon if epsilon is None else epsilon
        self.avoid_repeats = avoid_repeats
        self.max_pushes = max_pushes
        self.keep_in = keep_in
        self.pushes_in_a_row = 0
        self.failed: list[tuple[str, int, int, int]] = []  # (kind, rotation, row, col) since a success

    def q_maps(self, heightmaps: Heightmaps) -> dict[str, np.ndarray]:
        color, depth = heightmaps_to_tensors(heightmaps, self.device)
        was_training = self.net.training
        self.net.eval()
        with torch.no_grad(), autocast(self.device, self.config.precision):
            out = self.net(color, depth)
        self.net.train(was_training)
        return {kind: q[0].float().cpu().numpy() for kind, q in out.items()}

    def decide(self, heightmaps: Heightmaps) -> Decision:
        q_maps = self.q_maps(heightmaps)
        masks = action_masks(heightmaps, self.config.mask)
        allowed_q = self._with_clear_jaws(q_maps, masks, heightmaps) if self.config.clear_jaws else q_maps
        explored = bool(self.rng.random() < self.epsilon)
        explore_kind = PRIMITIVES[int(self.rng.integers(len(PRIMITIVES)))] if explored else None
        if self.max_pushes is not None and self.pushes_in_a_row >= self.max_pushes:
            explore_kind = "grasp"
        candidates = allowed_q
        if self.keep_in:
            inside = push_stays_inside(heightmaps.depth.shape, heightmaps.resolution,
                                       self.config.num_rotations)
            candidates = {**candidates, "push": np.where(inside, candidates["push"], -np.inf)}
        kind, q_value, rotation, row, col = choose(self._without_failed(candidates), masks, explore_kind)
        if not np.isfinite(q_value):  # every allowed action already failed: start afresh
            self.failed.clear()
            kind, q_value, rotation, row, col = choose(candidates, masks, explore_kind)
        if not np.isfinite(q_value):  # no push keeps inside: the best of the other primitive
            kind, q_value, rotation, row, col = choose(candidates, masks, None)
        from twin.perception import pixel_to_base

        position = pixel_to_base(row, col, heightmaps)
        angle = 2 * math.pi * rotation / self.config.num_rotations
        primitive = Primitive(kind=kind, position=tuple(float(v) for v in position), angle=angle,
                              pixel=(row, col), rotation=rotation)
        return Decision(primitive=primitive, q_value=q_value, q_maps=q_maps, masks=masks,
                        explored=explored, epsilon=self.epsilon, value_maps=allowed_q)

    def _with_clear_jaws(self, q_maps: dict[str, np.ndarray], masks: dict[str, np.ndarray],
                         heightmaps: Heightmaps) -> dict[str, np.ndarray]:
        """Grasp Q only where both open jaws reach their depth without landing on anything (the
        grasps the cell would not raise, see twin.perception.jaws); unchanged when no grasp is clear."""
        from twin.motion import DEFAULT_PARAMS
        from twin.perception.jaws import clear_grasp_rotations

        clear = clear_grasp_rotations(heightmaps.depth, masks["grasp"], self.config.num_rotations,
                                      heightmaps.resolution, DEFAULT_PARAMS.grasp_tcp_height)
        if not clear.any():
            return q_maps
        return {**q_maps, "grasp": np.where(clear, q_maps["grasp"], -np.inf)}

    def _without_failed(self, q_maps: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not self.failed:
            return q_maps
        q_maps = {kind: q.copy() for kind, q in q_maps.items()}
        r = REPEAT_RADIUS_PX
        for kind, rotation, row, col in self.failed:
            rotations: list[int] | slice = executed_rotations(kind, rotation, self.config.num_rotations)
            if kind == "grasp" and self._failed_grasps_near(row, col) >= GIVE_UP_AFTER:
                rotations = slice(None)
            q_maps[kind][rotations, max(0, row - r):row + r + 1, max(0, col - r):col + r + 1] = -np.inf
        return q_maps

    def _failed_grasps_near(self, row: int, col: int) -> int:
        r = REPEAT_RADIUS_PX
        return sum(kind == "grasp" and abs(row - row_) <= r and abs(col - col_) <= r
                   for kind, _, row_, col_ in self.failed)

    def state_dict(self) -> dict:
        """What the guards remember within an episode (a resumed run must remember it too)."""
        return {"failed": [list(entry) for entry in self.failed], "pushes_in_a_row": self.pushes_in_a_row}

    def load_state_dict(self, state: dict) -> None:
        self.failed = [tuple(entry) for entry in state.get("failed", [])]
        self.pushes_in_a_row = int(state.get("pushes_in_a_row", 0))

    def observe_outcome(self, decision: Decision, outcome: Outcome, next_heightmaps: Heightmaps,
                        terminal: bool = False) -> None:
        primitive = decision.primitive
        self.pushes_in_a_row = self.pushes_in_a_row + 1 if primitive.kind == "push" else 0
        if terminal:
            self.pushes_in_a_row = 0
        if self.avoid_repeats:
            if outcome.success or terminal:
                self.failed.clear()
            else:
                self.failed.append((primitive.kind, primitive.rotation, *primitive.pixel))


def heightmaps_to_tensors(heightmaps: Heightmaps, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """(1, 3, H, W) colour in [0, 1] and (1, 1, H, W) depth in metres."""
    color = torch.from_numpy(np.ascontiguousarray(heightmaps.color)).to(device).permute(2, 0, 1)
    depth = torch.from_numpy(np.ascontiguousarray(heightmaps.depth, dtype=np.float32)).to(device)
    return color[None].float() / 255.0, depth[None, None]


def load_policy(checkpoint: str | Path | None = None, mask: str | None = None, epsilon: float = 0.0,
                seed: int = 0, device: str | None = None, avoid_repeats: bool = True,
                max_pushes: int | None = 3, keep_in: bool = True) -> LearnedPolicy:
    """A greedy (epsilon 0 unless asked) policy from a `twin train` checkpoint."""
    from twin.learning.checkpoint import POLICY_KEYS, load_checkpoint

    payload = load_checkpoint(Path(checkpoint) if checkpoint else DEFAULT_MODEL, require=POLICY_KEYS)
    config = LearningConfig.from_dict(payload["config"])
    if mask is not None:
        config = LearningConfig.from_dict({**config.to_dict(), "mask": mask})
    net = config.make_network()
    try:
        net.load_state_dict(payload["model"])
    except (RuntimeError, TypeError, AttributeError) as error:  # torch's message spans many lines
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigError(f"checkpoint {checkpoint or DEFAULT_MODEL}: its weights do not fit its config "
                          f"({first})") from None
    return LearnedPolicy(net, config, np.random.default_rng(seed), pick_device(device), epsilon=epsilon,
                         avoid_repeats=avoid_repeats, max_pushes=max_pushes, keep_in=keep_in)


@register_policy("learned")
def make_learned_policy(checkpoint: str | Path | None = None, seed: int = 0, **_: object) -> LearnedPolicy:
    return load_policy(checkpoint, seed=seed)
