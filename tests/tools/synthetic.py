"""A synthetic event stream over a real SimWorld, for the viewers' tests, benchmark and screenshots.

The observations are real (the SimWorld's camera rendered, heightmaps and masks from
twin.perception); the Q-maps are smooth made-up scores over the objects (so heat maps have
something to show without a trained net); the arm sweeps between the park pose and an IK pose
above the chosen pixel. Nothing is simulated physically here: the viewers only draw events, and the
runtime loop (twin.runtime) publishes the real ones. A twin.runtime.RunControl gates the steps
(pause / resume / single step / stop) as it gates the real loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from twin.events import DecisionEvent, EventBus, JointStateEvent, ObservationEvent, OutcomeEvent
from twin.perception.heightmap import make_heightmaps, pixel_to_base
from twin.perception.masks import grasp_mask, push_mask
from twin.types import Heightmaps, Outcome, Primitive

ROTATIONS = 16


def synthetic_q_maps(heightmaps: Heightmaps, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """(R, H, W) grasp and push scores: high over objects (grasp) / around them (push), varying
    smoothly with rotation."""
    depth = heightmaps.depth
    objects = (depth > 0.005).astype(np.float32)
    sigma = max(depth.shape) / 40
    body = cv2.GaussianBlur(objects, (0, 0), sigma)
    ring = np.clip(cv2.GaussianBlur(objects, (0, 0), 3 * sigma) - body, 0, None)
    phase = cv2.GaussianBlur(rng.uniform(0, 2 * np.pi, depth.shape).astype(np.float32), (0, 0), 4 * sigma)
    phase = (phase - phase.mean()) * 40.0
    angles = np.arange(ROTATIONS, dtype=np.float32)[:, None, None] * (2 * np.pi / ROTATIONS)
    grasp = body[None] * (0.55 + 0.45 * np.cos(2 * angles + phase[None]))
    push = ring[None] / max(float(ring.max()), 1e-6) * (0.5 + 0.5 * np.cos(angles + phase[None]))
    return {"grasp": grasp.astype(np.float32), "push": 0.8 * push.astype(np.float32)}


def synthetic_decision(step: int, episode: int, heightmaps: Heightmaps, rng: np.random.Generator,
                       epsilon: float = 0.1) -> DecisionEvent:
    """The argmax of the synthetic maps inside the perception masks."""
    q_maps = synthetic_q_maps(heightmaps, rng)
    masks = {"grasp": grasp_mask(heightmaps.depth), "push": push_mask(heightmaps.depth,
                                                                      resolution=heightmaps.resolution)}
    best = None
    for kind, maps in q_maps.items():
        allowed = np.where(masks[kind][None], maps, -np.inf)
        k, row, col = np.unravel_index(int(np.argmax(allowed)), allowed.shape)
        if np.isfinite(allowed[k, row, col]) and (best is None or allowed[k, row, col] > best[0]):
            best = (float(allowed[k, row, col]), kind, int(k), int(row), int(col))
    if best is None:  # nothing seen: push across the middle
        size = heightmaps.depth.shape[0]
        best = (0.0, "push", 0, size // 2, size // 2)
    q_value, kind, k, row, col = best
    primitive = Primitive(kind, pixel_to_base(row, col, heightmaps), k * 2 * math.pi / ROTATIONS,
                          pixel=(row, col), rotation=k)
    return DecisionEvent(step=step, episode=episode, primitive=primitive, q_value=q_value, q_maps=q_maps,
                         masks=masks, epsilon=epsilon, explored=False)


def joint_sweep(q_start: np.ndarray, q_end: np.ndarray, duration: float, rate_hz: float) -> np.ndarray:
    """(K, 6) joints moving smoothly from q_start to q_end at `rate_hz` samples per second."""
    count = max(2, int(round(duration * rate_hz)) + 1)
    s = np.linspace(0.0, 1.0, count)
    s = s * s * (3 - 2 * s)
    return q_start[None] + s[:, None] * (q_end - q_start)[None]


class SyntheticRun:
    """Publishes observation / decision / joint-state / outcome events for `steps` actions."""

    def __init__(self, world: Any, bus: EventBus, control: Any = None, seed: int = 0,
                 joint_rate_hz: float = 50.0, motion_time: float = 1.0) -> None:
        from twin.kinematics import Kinematics
        from twin.sim.camera import SimCamera

        self.world = world
        self.bus = bus
        self.control = control
        self.rng = np.random.default_rng(seed)
        self.camera = SimCamera(world, noise=False)
        self.kinematics = Kinematics(world.config.robot.tcp_offset)
        self.joint_rate_hz = joint_rate_hz
        self.motion_time = motion_time
        self.park = np.radians(world.config.robot.park_deg)
        self.step = 0
        self.episode = 0
        self.sim_time = 0.0

    def observe(self) -> ObservationEvent:
        frame = self.camera.read()
        pose = self.world.camera_pose
        heightmaps = make_heightmaps(frame, pose, self.world.config.workspace.bounds,
                                     self.world.config.workspace.heightmap_size)
        return ObservationEvent(step=self.step, episode=self.episode, frame=frame, heightmaps=heightmaps,
                                camera_pose=pose)

    def _target_joints(self, primitive: Primitive) -> np.ndarray:
        from twin.motion import tool_down_pose

        x, y, z = primitive.position
        try:
            return self.kinematics.ik(tool_down_pose(x, y, z + 0.05, primitive.angle), q_current=self.park)
        except Exception:  # an unreachable made-up target: just wave the arm
            return self.park + np.radians([-60, 20, 10, 0, 20, 30])

    def publish_motion(self, q_start: np.ndarray, q_end: np.ndarray) -> None:
        object_poses = self.world.object_poses()
        for q in joint_sweep(q_start, q_end, self.motion_time, self.joint_rate_hz):
            self.sim_time += 1.0 / self.joint_rate_hz
            self.bus.publish(JointStateEvent(time=self.sim_time, measured=q, commanded=q + 0.02,
                                             gripper_width=0.033, object_poses=object_poses))

    def run_step(self, on_step: Callable[[int], None] | None = None) -> DecisionEvent:
        observation = self.observe()
        self.bus.publish(observation)
        decision = synthetic_decision(self.step, self.episode, observation.heightmaps, self.rng)
        self.bus.publish(decision)
        target = self._target_joints(decision.primitive)
        self.publish_motion(self.park, target)
        self.publish_motion(target, self.park)
        success = bool(self.rng.random() < 0.6)
        reward = (1.0 if decision.primitive.kind == "grasp" else 0.5) if success else 0.0
        outcome = Outcome(decision.primitive, success=success, reward=reward, sim_time=2 * self.motion_time)
        self.bus.publish(OutcomeEvent(step=self.step, episode=self.episode, outcome=outcome,
                                      loss=float(self.rng.uniform(0.1, 0.5))))
        self.step += 1
        if on_step is not None:
            on_step(self.step)
        return decision

    def run(self, steps: int) -> None:
        """`steps` actions, each waiting for the control's turn (paused: wait; stop: end)."""
        done = 0
        while done < steps:
            if self.control is not None and not self.control.wait_turn(timeout=0.05):
                if self.control.stop_requested:
                    return
                continue
            self.run_step()
            if self.control is not None:
                self.control.record_action()
            done += 1
