"""Push and grasp primitives as joint-trajectory plans, made with the kinematics before anything moves.

A plan is a list of segments: joint trajectories (times from the segment's start, K x 6 radians, the
first row being where the previous segment ended) and gripper actions. Every Cartesian move is a
straight tool path: one IK solution per waypoint (seeded with the previous one, so the arm stays on
one branch), waypoints at most `waypoint_spacing` apart, timed by a smoothstep so the arm starts and
stops without a jerk. Free moves between far-apart poses (from the park pose to above the target)
are joint-space moves. Every trajectory passes `SafetyLimits.check_joint_trajectory`, so a plan that
exists is safe; an unreachable or unsafe primitive raises UnreachableError / SafetyError instead.

Tool orientation: the gripper points straight down (tool z = Base -z) and the jaws close along the
tool's y axis (the XEG-32's jaws slide along the flange x axis, which is tool0's y axis). A grasp at
angle phi closes the jaws along (cos phi, sin phi). A push moves the closed gripper 5 cm along phi
with the same tool yaw, so one closed jaw leads (its 19 mm wide end face pushes, 28 mm ahead of the
tcp); perception's push ring keeps the start at least a closed-jaw length away from every object, so
the jaw lands beside the object whatever the yaw. The gripper is symmetric, so a yaw and yaw + pi are
the same tool: the one the arm reaches with less joint motion is used (mostly a shorter J6 turn; it
also avoids flipping the wrist, whose joint-space swings sweep the tool far out).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from twin.config import CellConfig
from twin.errors import UnreachableError
from twin.poses import top_down_pose
from twin.safety import SafetyLimits
from twin.types import Workspace

GripperAction = Literal["open", "close"]


@dataclass(frozen=True)
class MotionParams:
    """Heights (metres above the table or a surface), speeds and spacing of the primitives."""

    approach_height: float = 0.08  # pre-grasp / pre-push tcp height above the target point
    grasp_depth: float = 0.012  # tcp below the top surface at the grasp point
    min_tcp_height: float = 0.010  # tcp never lower than this above the table (jaw tips below it)
    push_clearance: float = 0.012  # tcp above the surface under the push's start point
    push_length: float = 0.05
    carry_height: float = 0.15  # tcp above the table while carrying to the bin
    release_height: float = 0.10  # tcp above the table when the jaws open inside the bin's walls
    linear_speed: float = 0.50  # peak tool speed on free straight lines (m/s)
    # peak tool speed while an object is in the jaws (lift, carry, lower); held blocks no longer slip
    # out at this speed since the sim arm runs MuJoCo's no-slip solver while holding (twin.sim.arm)
    carry_speed: float = 0.50
    contact_speed: float = 0.25  # peak tool speed on descents and pushes (m/s)
    joint_speed_fraction: float = 0.6  # of the safety speed caps
    waypoint_spacing: float = 0.008  # m between IK waypoints on straight lines
    joint_spacing: float = 0.03  # rad between samples of joint-space moves
    max_branch_jump: float = 0.35  # rad between neighbouring IK waypoints before it counts as a flip
    grasp_force: float = 1.0  # XEG-32 force level (0, 1]

    def grasp_tcp_height(self, surface: float | np.ndarray) -> float | np.ndarray:
        """How high above the table the tcp closes a grasp at a surface `surface` m above the table
        (before any limit from what the open jaws would land on)."""
        return np.maximum(surface - self.grasp_depth, self.min_tcp_height)


DEFAULT_PARAMS = MotionParams()


@dataclass
class MoveSegment:
    """A joint trajectory: q[0] is where the arm is when the segment starts, times[0] = 0."""

    name: str
    times: np.ndarray
    q: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])


@dataclass
class GripperSegment:
    name: str
    action: GripperAction
    force: float = 1.0


Segment = MoveSegment | GripperSegment


@dataclass
class MotionPlan:
    """A primitive as segments; `info` keeps the chosen yaw and tool targets for logs and viewers."""

    kind: str
    segments: list[Segment]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Planned seconds of arm motion (gripper actions excluded)."""
        return sum(s.duration for s in self.segments if isinstance(s, MoveSegment))

    def index(self, name: str) -> int:
        return next(i for i, s in enumerate(self.segments) if s.name == name)

    @property
    def final_q(self) -> np.ndarray:
        return next(s.q[-1] for s in reversed(self.segments) if isinstance(s, MoveSegment))


def tool_down_pose(x: float, y: float, z: float, phi: float) -> np.ndarray:
    """4x4 tcp pose pointing straight down with the jaws closing along (cos phi, sin phi)."""
    return top_down_pose((x, y, z), phi)


def _length_inside(ws: Workspace, x: float, y: float, phi: float, length: float) -> float:
    """How far from (x, y) along phi, at most `length`, the tool stays inside the workspace."""
    axes = ((x, np.cos(phi), ws.x_min, ws.x_max), (y, np.sin(phi), ws.y_min, ws.y_max))
    for coordinate, step, low, high in axes:
        if step > 1e-12:
            length = min(length, (high - coordinate) / step)
        elif step < -1e-12:
            length = min(length, (low - coordinate) / step)
    return max(0.0, float(length))


def _smoothstep(count: int) -> np.ndarray:
    """s(tau) = 3 tau^2 - 2 tau^3 at `count` uniform times tau in [0, 1] (zero speed at both ends)."""
    tau = np.linspace(0.0, 1.0, count)
    return tau * tau * (3.0 - 2.0 * tau)


class MotionPlanner:
    """Turns primitives into safe joint-trajectory plans for one cell (kinematics + limits + config)."""

    def __init__(
        self,
        kinematics: Any,
        limits: SafetyLimits,
        config: CellConfig,
        params: MotionParams = DEFAULT_PARAMS,
    ) -> None:
        self.kinematics = kinematics
        self.limits = limits
        self.config = config
        self.params = params
        self.workspace = config.workspace.bounds

    # -- primitives -------------------------------------------------------------------------------

    def plan_grasp(
        self,
        x: float,
        y: float,
        z: float,
        phi: float,
        q_current: np.ndarray,
        drop_xy: tuple[float, float] | None = None,
        floor_z: float | None = None,
    ) -> MotionPlan:
        """Open, move above (x, y), descend, close, lift, carry over the bin, lower, release, rise.

        z is the surface height (Base frame) at the grasp point, e.g. from the depth heightmap;
        drop_xy where over the bin to release (default its centre; see bin_drop_spots); floor_z the
        lowest tcp height the descent may reach (the open jaws' landing, see CellEnv.grasp_floor).
        """
        p = self.params
        self._check_in_workspace(x, y)
        table = self.workspace.table_z
        grasp_z = max(table + float(p.grasp_tcp_height(z - table)), -np.inf if floor_z is None else floor_z)
        above_z = grasp_z + p.approach_height
        carry_z = max(table + p.carry_height, above_z)
        yaw, q_above = self._choose_yaw(x, y, above_z, phi, q_current)
        bin_x, bin_y = self.config.bin.center if drop_xy is None else drop_xy
        targets = {
            "above": (x, y, above_z),
            "grasp": (x, y, grasp_z),
            "lift": (x, y, carry_z),
            "bin": (bin_x, bin_y, carry_z),
            "release": (bin_x, bin_y, table + max(p.release_height, self.config.bin.wall_height + 0.02)),
        }
        approach = self._joint_move("approach", q_current, q_above)
        descend = self._line("descend", q_above, targets["above"], targets["grasp"], yaw, p.contact_speed)
        lift = self._line("lift", descend.q[-1], targets["grasp"], targets["lift"], yaw, p.carry_speed)
        carry = self._line("carry", lift.q[-1], targets["lift"], targets["bin"], yaw, p.carry_speed)
        # lower into the bin before opening (a drop from the carry height scatters and piles objects)
        lower = self._line("lower", carry.q[-1], targets["bin"], targets["release"], yaw, p.carry_speed)
        rise = self._line("rise", lower.q[-1], targets["release"], targets["bin"], yaw, p.linear_speed)
        segments: list[Segment] = [
            GripperSegment("open", "open"),
            approach,
            descend,
            GripperSegment("close", "close", p.grasp_force),
            lift,
            carry,
            lower,
            GripperSegment("release", "open"),
            rise,
        ]
        return MotionPlan("grasp", segments, {"yaw": yaw, "targets": targets})

    def plan_push(self, x: float, y: float, z: float, phi: float, q_current: np.ndarray) -> MotionPlan:
        """Close, move above (x, y), descend beside the object, push along phi, rise.

        The push goes `push_length` along phi, shortened where the workspace edge comes first (VPG
        clips the end point to the workspace; shortening along phi keeps the push's direction).
        """
        p = self.params
        self._check_in_workspace(x, y)
        ws = self.workspace
        push_z = max(z, ws.table_z) + p.push_clearance
        push_z = max(push_z, ws.table_z + p.min_tcp_height)
        length = _length_inside(ws, x, y, phi, p.push_length)
        end_x, end_y = x + length * np.cos(phi), y + length * np.sin(phi)
        above_z = push_z + p.approach_height
        yaw, q_above = self._choose_yaw(x, y, above_z, phi, q_current)
        targets = {
            "above": (x, y, above_z),
            "start": (x, y, push_z),
            "end": (end_x, end_y, push_z),
            "retreat": (end_x, end_y, above_z),
        }
        approach = self._joint_move("approach", q_current, q_above)
        descend = self._line("descend", q_above, targets["above"], targets["start"], yaw, p.contact_speed)
        push = self._line("push", descend.q[-1], targets["start"], targets["end"], yaw, p.contact_speed)
        retreat = self._line("retreat", push.q[-1], targets["end"], targets["retreat"], yaw, p.contact_speed)
        segments: list[Segment] = [
            GripperSegment("close", "close", p.grasp_force),
            approach,
            descend,
            push,
            retreat,
        ]
        return MotionPlan("push", segments, {"yaw": yaw, "targets": targets, "push_length": length})

    def plan_joint_move(self, q_current: np.ndarray, q_target: np.ndarray, name: str = "move") -> MotionPlan:
        """A single safe joint-space move (parking, homing)."""
        self.limits.check_joint_limits(np.asarray(q_target, dtype=float))
        return MotionPlan("move", [self._joint_move(name, q_current, q_target)])

    # -- building blocks ----------------------------------------------------------------------------

    def _check_in_workspace(self, x: float, y: float) -> None:
        ws = self.workspace
        if not ws.contains_xy(x, y):
            raise UnreachableError(
                f"primitive at x = {x:.3f}, y = {y:.3f} m is outside the workspace "
                f"x {ws.x_min:.3f}..{ws.x_max:.3f}, y {ws.y_min:.3f}..{ws.y_max:.3f} m"
            )

    def _choose_yaw(
        self, x: float, y: float, z: float, phi: float, q_current: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """phi or phi + pi, whichever the arm reaches with less joint motion (mostly the wrist, J6);
        with its IK solution."""
        solutions: list[tuple[float, float, np.ndarray]] = []
        failure: UnreachableError | None = None
        for yaw in (phi, phi + np.pi):
            yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
            try:
                q = self.kinematics.ik(tool_down_pose(x, y, z, yaw), frame="tcp", q_current=q_current)
            except UnreachableError as error:
                failure = error
                continue
            distance = float(np.linalg.norm(np.asarray(q) - q_current))  # J6 alone ties with a flipped wrist
            solutions.append((distance, yaw, np.asarray(q, dtype=float)))
        if not solutions:
            raise UnreachableError(f"no IK solution above ({x:.3f}, {y:.3f}, {z:.3f}): {failure}")
        _, yaw, q = min(solutions, key=lambda item: item[0])
        return yaw, q

    def _joint_move(self, name: str, q_start: np.ndarray, q_end: np.ndarray) -> MoveSegment:
        p = self.params
        q_start = np.asarray(q_start, dtype=float)
        delta = np.asarray(q_end, dtype=float) - q_start
        count = max(2, int(np.ceil(np.max(np.abs(delta)) / p.joint_spacing)) + 1)
        s = _smoothstep(count)
        q = q_start + s[:, None] * delta
        # smoothstep peaks at 1.5x the mean speed
        caps = self.limits.max_speed * p.joint_speed_fraction
        duration = max(0.1, float(np.max(1.5 * np.abs(delta) / caps)))
        times = self._retime(np.linspace(0.0, duration, count), q)
        self.limits.check_joint_trajectory(times, q)
        return MoveSegment(name, times, q)

    def _line(
        self,
        name: str,
        q_start: np.ndarray,
        start: tuple[float, float, float],
        end: tuple[float, float, float],
        yaw: float,
        speed: float,
    ) -> MoveSegment:
        """A straight tcp path from start to end (the arm is at q_start == IK(start) already)."""
        p = self.params
        start_v, end_v = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        length = float(np.linalg.norm(end_v - start_v))
        count = max(2, int(np.ceil(1.5 * length / p.waypoint_spacing)) + 1)
        s = _smoothstep(count)
        q = np.empty((count, 6))
        q[0] = q_start
        for k in range(1, count):
            point = start_v + s[k] * (end_v - start_v)
            q[k] = self.kinematics.ik(tool_down_pose(*point, yaw), frame="tcp", q_current=q[k - 1])
            jump = float(np.max(np.abs(q[k] - q[k - 1])))
            if jump > p.max_branch_jump:
                raise UnreachableError(
                    f"{name}: the straight path through {np.round(point, 3).tolist()} needs a "
                    f"{np.degrees(jump):.0f} deg joint jump (IK branch change); no straight tool path"
                )
        duration = max(0.1, 1.5 * length / speed)
        times = self._retime(np.linspace(0.0, duration, count), q)
        self.limits.check_joint_trajectory(times, q)
        return MoveSegment(name, times, q)

    def _retime(self, times: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Stretch times uniformly until no joint exceeds its share of the speed cap."""
        caps = self.limits.max_speed * self.params.joint_speed_fraction
        speeds = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
        ratio = float(np.max(speeds / caps)) if len(q) > 1 else 0.0
        return times * ratio if ratio > 1.0 else times


def bin_drop_spots(
    config: CellConfig, margin: float = 0.03, spacing: float = 0.033
) -> list[tuple[float, float]]:
    """Release points on a grid over the bin, `margin` inside its walls, every second one first so
    that consecutive drops land apart: dropping every object on one spot would stack them above the
    walls (the default bin takes 20 spots, more than the 16 objects of the largest scene)."""
    (cx, cy), (sx, sy) = config.bin.center, config.bin.size
    xs = np.arange(cx - sx / 2 + margin, cx + sx / 2 - margin + 1e-9, spacing)
    ys = np.arange(cy - sy / 2 + margin, cy + sy / 2 - margin + 1e-9, spacing)
    xs = xs + (cx - xs.mean()) if len(xs) else np.array([cx])
    ys = ys + (cy - ys.mean()) if len(ys) else np.array([cy])
    grid = [(float(x), float(y)) for y in ys for x in xs]
    return grid[::2] + grid[1::2]


def plan_grasp(
    x: float, y: float, z: float, phi: float, *, planner: MotionPlanner, q_current: np.ndarray
) -> MotionPlan:
    """Module-level form of MotionPlanner.plan_grasp (raises UnreachableError / SafetyError)."""
    return planner.plan_grasp(x, y, z, phi, q_current)


def plan_push(
    x: float, y: float, z: float, phi: float, *, planner: MotionPlanner, q_current: np.ndarray
) -> MotionPlan:
    """Module-level form of MotionPlanner.plan_push (raises UnreachableError / SafetyError)."""
    return planner.plan_push(x, y, z, phi, q_current)


__all__ = [
    "DEFAULT_PARAMS",
    "GripperSegment",
    "MotionParams",
    "MotionPlan",
    "MotionPlanner",
    "MoveSegment",
    "plan_grasp",
    "plan_push",
    "tool_down_pose",
]
