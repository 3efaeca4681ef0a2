"""Forward/inverse kinematics and Jacobians of the RA605 + XEG-32 with Pinocchio.

The model is built from the robot's MJCF (robots/ra605/ra605.xml, the one the twin simulates) with
Pinocchio's MJCF parser, the tcp frame moved to the cell's tcp offset and the jaws locked open.
Every pose is a 4x4 transform in the HIWIN controller Base frame (0.375 m above base_link, same
axes); joints are radians J1..J6.

IK is damped least squares on the SE(3) log error (Pinocchio's log6/Jlog6), clamping to the joint
limits at each step. It starts from q_current (the arm's branch: the nearest solution in practice).
Only when that fails does it seed from a fixed, seeded table of joint samples whose wrist centre and
wrist orientation are nearest the target, keeping the solution nearest q_current among the few that
converge; then from branch seeds (shoulder front/back, elbow up/down, wrist flip). A pose it cannot
reach raises UnreachableError saying which limit stops it and by how much, never a nearest miss.

An instance holds one Pinocchio Data: use one instance per thread.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from twin.description import (
    BASE_HEIGHT,
    DEFAULT_TCP_OFFSET,
    JAW_JOINTS,
    JAW_TRAVEL,
    JOINT_NAMES,
    MJCF_PATH,
    check_tcp_offset,
    robot_spec,
)
from twin.errors import UnreachableError

FRAMES = ("base", "flange", "tool0", "tcp") + tuple(f"link_{i}" for i in range(1, 7))
HOME = np.radians([0.0, 0.0, 0.0, 0.0, -90.0, 0.0])
POSITION_TOL = 1e-6  # m: IK stops when the frame is this close ...
ROTATION_TOL = 1e-6  # rad: ... and this well aligned
TABLE_SEEDS = 8  # table samples tried when q_current does not converge ...
TABLE_TRIES_AFTER_SOLUTION = 2  # ... and after the first solution this many more: nearest q_current wins
STALL_WINDOW = 8  # iterations between progress checks in damped least squares ...
STALL_RATIO = 0.25  # ... which stops when the squared error did not shrink by this factor
TABLE_ROTATION_WEIGHT = 0.1  # m per unit of Frobenius rotation distance in the seed metric
_TURNS = np.arange(-2.0, 3.0)  # whole turns tried when choosing among equal joint angles
_BOX_CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
_AXIS_OFFSETS = np.vstack([np.eye(3), -np.eye(3)])


class Kinematics:
    """The arm's kinematics in the Base frame for a given tcp offset (flange to jaw-tip centre, m)."""

    def __init__(
        self,
        tcp_offset: float = DEFAULT_TCP_OFFSET,
        max_iterations: int = 40,
        seed_table_size: int = 4096,
        seed: int = 0,
    ) -> None:
        self.tcp_offset = float(tcp_offset)
        self.max_iterations = max_iterations
        check_tcp_offset(self.tcp_offset)
        full = _model_from_mjcf(self.tcp_offset)
        q_open = pin.neutral(full)
        for name in JAW_JOINTS:
            q_open[full.joints[full.getJointId(name)].idx_q] = JAW_TRAVEL
        locked = [full.getJointId(name) for name in JAW_JOINTS]
        self.model = pin.buildReducedModel(full, locked, q_open)
        self.data = self.model.createData()
        if tuple(self.model.names[1:]) != JOINT_NAMES:
            raise RuntimeError(f"unexpected joint order {list(self.model.names[1:])}")
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.joint_names = JOINT_NAMES
        missing = [name for name in FRAMES if not self.model.existFrame(name)]
        if missing:
            raise RuntimeError(f"the MJCF lacks frames {missing}")
        self._frame_ids = {name: self.model.getFrameId(name) for name in FRAMES}
        placements = [self.model.jointPlacements[j].translation for j in range(1, 7)]
        self._shoulder_offset = float(placements[1][1])  # joint_2 sits 30 mm forward of the J1 axis
        # shoulder (joint_2) to wrist centre (link_5's origin) at full stretch: 340 + |(40, 338)| mm
        self._reach = float(np.linalg.norm(placements[2]) + np.linalg.norm(placements[3] + placements[4]))
        self._wrist_in_link_6 = -placements[5]  # link_5's origin, on joint_6's axis
        self._base_link_from_base = pin.SE3(np.eye(3), np.array([0.0, 0.0, BASE_HEIGHT]))
        self._seeds = self._branch_seeds()
        self._build_seed_table(seed_table_size, seed)
        self._build_link_points()

    # -- forward kinematics ----------------------------------------------------------------------

    def _frame_id(self, frame: str) -> int:
        try:
            return self._frame_ids[frame]
        except KeyError:
            raise ValueError(f"frame {frame!r}: expected one of {', '.join(FRAMES)}") from None

    def _check_q(self, q: Sequence[float]) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joints {np.asarray(q).tolist()}: expected 6 finite angles in radians")
        return q

    def fk(self, q: Sequence[float], frame: str = "tool0") -> np.ndarray:
        """4x4 pose of a frame (base, flange, tool0, tcp, link_1..link_6) in the Base frame."""
        fid = self._frame_id(frame)
        pin.forwardKinematics(self.model, self.data, self._check_q(q))
        pose = pin.updateFramePlacement(self.model, self.data, fid).homogeneous
        pose[2, 3] -= BASE_HEIGHT
        return pose

    def jacobian(self, q: Sequence[float], frame: str = "tcp") -> np.ndarray:
        """6x6 Jacobian of a frame: rows vx vy vz wx wy wz of the frame origin in Base axes."""
        fid = self._frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, self._check_q(q), fid, pin.LOCAL_WORLD_ALIGNED)

    def within_limits(self, q: Sequence[float], tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # -- inverse kinematics ----------------------------------------------------------------------

    def ik(
        self, target: np.ndarray, frame: str = "tcp", q_current: Sequence[float] | None = None
    ) -> np.ndarray:
        """Joints (6,) that put `frame` at the 4x4 Base-frame `target`, within the joint limits,
        nearest q_current (home when None). Raises UnreachableError when no solution exists."""
        fid = self._frame_id(frame)
        target = np.asarray(target, dtype=float)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            raise ValueError(f"target of shape {target.shape}: expected a finite 4x4 pose")
        rot = target[:3, :3]
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ValueError("target rotation is not a rotation matrix")
        start = HOME if q_current is None else np.clip(self._check_q(q_current), self.lower, self.upper)
        desired = self._base_link_from_base * pin.SE3(rot.copy(), target[:3, 3].copy())

        q = self._solve(fid, desired, start, bounded=True)
        if q is not None:
            return self._nearest_equivalent(q, start)
        solutions, tries_left = [], TABLE_SEEDS
        for seed in self._table_seeds(fid, desired):
            q = self._solve(fid, desired, seed, bounded=True)
            tries_left -= 1
            if q is not None:
                solutions.append(self._nearest_equivalent(q, start))
                tries_left = min(tries_left, TABLE_TRIES_AFTER_SOLUTION)
            if tries_left == 0:
                break
        if not solutions:
            branch = sorted(
                self._seeds_for(desired, fid), key=lambda seed: float(np.sum((seed - start) ** 2))
            )
            for seed in branch:  # nearest branch first
                q = self._solve(fid, desired, seed, bounded=True)
                if q is not None:
                    solutions.append(self._nearest_equivalent(q, start))
                    break
        if solutions:
            return min(solutions, key=lambda s: float(np.sum((s - start) ** 2)))
        raise UnreachableError(self._why_unreachable(fid, desired, frame, start))

    def _solve(self, fid: int, desired: pin.SE3, seed: np.ndarray, bounded: bool) -> np.ndarray | None:
        """Damped least squares from one seed; None when it does not converge."""
        model, data = self.model, self.data
        q = seed.copy()
        checkpoint = math.inf
        for iteration in range(self.max_iterations):
            pin.forwardKinematics(model, data, q)
            current = pin.updateFramePlacement(model, data, fid)
            error_pose = current.actInv(desired)
            err = pin.log6(error_pose).vector
            if np.dot(err[:3], err[:3]) < POSITION_TOL**2 and np.dot(err[3:], err[3:]) < ROTATION_TOL**2:
                return q
            if iteration % STALL_WINDOW == 0:  # converging runs shrink the error fast: give up on a stall
                size = float(np.dot(err, err))
                if size > STALL_RATIO * checkpoint:
                    return None
                checkpoint = size
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            jac = pin.Jlog6(error_pose.inverse()) @ jac
            damping = 1e-10 + 1e-3 * float(np.dot(err, err))
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            step_norm = np.max(np.abs(step))
            if step_norm > 0.5:  # keep steps inside the region where the linearisation holds
                step *= 0.5 / step_norm
            q = q + step
            if bounded:
                np.clip(q, self.lower, self.upper, out=q)
        return None

    def _nearest_equivalent(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Joints that turn more than a full circle (J4 +-190, J6 +-360 deg) have several equal
        angles; pick the one nearest the reference that is inside the limits."""
        q = q.copy()
        for i in range(6):
            candidates = q[i] + 2 * math.pi * _TURNS
            inside = candidates[(candidates >= self.lower[i]) & (candidates <= self.upper[i])]
            if inside.size:
                q[i] = inside[np.argmin(np.abs(inside - reference[i]))]
        return q

    def _build_seed_table(self, size: int, seed: int) -> None:
        """Random joint samples within the limits (seeded: IK is reproducible), with where each puts
        the wrist centre and how it turns link_6: IK seeds from the samples nearest a target."""
        rng = np.random.default_rng(seed)
        self._table_q = rng.uniform(self.lower, self.upper, size=(size, 6))
        wrists, rotations = np.empty((size, 3)), np.empty((size, 9))
        for i, q in enumerate(self._table_q):
            pin.forwardKinematics(self.model, self.data, q)
            placement = self.data.oMi[6]
            wrists[i] = placement.act(self._wrist_in_link_6)
            rotations[i] = placement.rotation.ravel()
        self._table_wrist, self._table_rot = wrists, rotations

    def _table_seeds(self, fid: int, desired: pin.SE3) -> np.ndarray:
        """The table samples nearest the target: wrist centre distance (m) plus a rotation term."""
        frame = self.model.frames[fid]
        if frame.parentJoint != 6:
            return self._table_q[:0]
        joint_pose = desired * frame.placement.inverse()
        wrist = joint_pose.act(self._wrist_in_link_6)
        cost = np.sum((self._table_wrist - wrist) ** 2, axis=1) + TABLE_ROTATION_WEIGHT**2 * np.sum(
            (self._table_rot - joint_pose.rotation.ravel()) ** 2, axis=1
        )
        nearest = np.argpartition(cost, TABLE_SEEDS)[:TABLE_SEEDS]
        return self._table_q[nearest[np.argsort(cost[nearest])]]

    def _branch_seeds(self) -> list[np.ndarray]:
        """Joint seeds covering the arm's branches: elbow up/down, wrist flip (J1 filled per target)."""
        seeds = []
        for q2, q3 in (
            (0.0, 0.0),
            (math.radians(-40), math.radians(60)),
            (math.radians(30), math.radians(-40)),
            (math.radians(-60), math.radians(150)),
        ):
            for q4, q5 in (
                (0.0, math.radians(-90)),
                (0.0, math.radians(90)),
                (math.pi, math.radians(-60)),
                (0.0, math.radians(-30)),
            ):
                seeds.append(np.array([0.0, q2, q3, q4, q5, 0.0]))
        return seeds

    def _wrist_centre(self, fid: int, desired: pin.SE3) -> np.ndarray:
        """Where link_5's origin (the wrist centre) must be for this target, in base_link coordinates.
        It lies on joint_6's axis 86.5 mm behind link_6's origin, whatever q6 is."""
        frame = self.model.frames[fid]
        if frame.parentJoint != 6:
            return desired.translation
        return desired.act(frame.placement.actInv(self._wrist_in_link_6))

    def _seeds_for(self, desired: pin.SE3, fid: int) -> list[np.ndarray]:
        wrist = self._wrist_centre(fid, desired)
        facing = math.atan2(-wrist[0], wrist[1])  # J1 that turns the arm (+y at zero) to the wrist
        seeds = []
        for q1 in (facing, facing + math.pi, facing - math.pi):
            if not self.lower[0] <= q1 <= self.upper[0]:
                continue
            for seed in self._seeds:
                s = seed.copy()
                s[0] = q1
                if abs(q1 - facing) > 1:  # reaching backwards: lean the shoulder back
                    s[1], s[2] = -s[1], s[2]
                seeds.append(s)
        return seeds

    def _why_unreachable(self, fid: int, desired: pin.SE3, frame: str, start: np.ndarray) -> str:
        wrist = self._wrist_centre(fid, desired)
        facing = math.atan2(-wrist[0], wrist[1])
        shoulder = np.array(
            [-math.sin(facing) * self._shoulder_offset, math.cos(facing) * self._shoulder_offset, BASE_HEIGHT]
        )
        distance = float(np.linalg.norm(wrist - shoulder))
        reach = self._reach
        where = f"{frame} at {np.round((desired.translation - [0, 0, BASE_HEIGHT]) * 1000, 1).tolist()} mm"
        if distance > reach + 1e-6:
            beyond = 1000 * (distance - reach)
            return f"{where}: the wrist centre would be {beyond:.1f} mm beyond the arm's reach"
        for seed in [start, *self._seeds_for(desired, fid)]:
            q = self._solve(fid, desired, seed, bounded=False)
            if q is None:
                continue
            q = self._nearest_equivalent(q, start)
            over = np.maximum(q - self.upper, 0.0) + np.maximum(self.lower - q, 0.0)
            i = int(np.argmax(over))
            limit = self.upper[i] if q[i] > self.upper[i] else self.lower[i]
            return (
                f"{where}: needs {JOINT_NAMES[i]} = {math.degrees(q[i]):.2f} deg, "
                f"{math.degrees(over[i]):.2f} deg beyond its limit {math.degrees(limit):.0f} deg"
            )
        return f"{where}: no joint solution found (too close to the arm's own axis or a singularity)"

    # -- link sample points for safety -----------------------------------------------------------

    def _build_link_points(self) -> None:
        """Per joint (link_1..link_6; the gripper rides on link_6): capsule end centres with their
        radii, and box corners, in the joint's frame, from the MJCF's collision geoms (the twin's,
        for this tcp offset). The jaws are taken fully open."""
        import mujoco

        model = robot_spec(self.tcp_offset).compile()
        data = mujoco.MjData(model)
        for name in JAW_JOINTS:
            data.qpos[model.joint(name).qposadr[0]] = JAW_TRAVEL
        mujoco.mj_kinematics(model, data)  # q = 0: every link frame is the joint frame Pinocchio uses
        groups = {
            j: {"ends": [], "radii": [], "corners": [], "end_names": [], "corner_names": []}
            for j in range(1, 7)
        }
        for geom in range(model.ngeom):
            if not (model.geom_contype[geom] or model.geom_conaffinity[geom]):
                continue  # drawn only
            body = model.body(model.geom_bodyid[geom]).name
            if body == "base_link":
                continue  # bolted to the table
            j = int(body[-1]) if body.startswith("link_") else 6
            group = groups[j]
            frame = model.body(f"link_{j}").id
            frame_rot = data.xmat[frame].reshape(3, 3)
            rot = frame_rot.T @ data.geom_xmat[geom].reshape(3, 3)
            pos = frame_rot.T @ (data.geom_xpos[geom] - data.xpos[frame])
            size = model.geom_size[geom]
            if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                # MuJoCo's capsule z runs from fromto's second point to its first
                group["ends"] += [pos + rot[:, 2] * size[1], pos - rot[:, 2] * size[1]]
                group["radii"] += [size[0], size[0]]
                group["end_names"] += [body] * 12
            elif model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX:
                group["corners"] += list(pos + (_BOX_CORNERS * size) @ rot.T)
                group["corner_names"] += [body] * 8
            else:
                raise RuntimeError(f"{body}: a collision geom that is neither a capsule nor a box")
        self._link_groups = []
        names: list[str] = []
        for j, group in groups.items():
            self._link_groups.append(
                (
                    j,
                    np.array(group["ends"]).reshape(-1, 3),
                    np.array(group["radii"]),
                    np.array(group["corners"]).reshape(-1, 3),
                )
            )
            names += group["end_names"] + group["corner_names"]
        self.link_point_names: tuple[str, ...] = tuple(names)

    def link_points(self, q: Sequence[float]) -> np.ndarray:
        """(N, 3) points in the Base frame whose axis-aligned bounds are exactly those of every
        moving link's collision geometry (capsule ends +- radius along x, y, z; box corners), the
        gripper with open jaws included. So `z >= floor` for all points means no link is below the
        floor. `link_point_names[i]` names the link of point i."""
        pin.forwardKinematics(self.model, self.data, self._check_q(q))
        out = []
        for j, ends, radii, corners in self._link_groups:
            placement = self.data.oMi[j]
            rot, pos = placement.rotation, placement.translation
            if len(ends):
                centres = ends @ rot.T + pos
                out.append((centres[:, None, :] + radii[:, None, None] * _AXIS_OFFSETS[None]).reshape(-1, 3))
            if len(corners):
                out.append(corners @ rot.T + pos)
        points = np.vstack(out)
        points[:, 2] -= BASE_HEIGHT
        return points


def _model_from_mjcf(tcp_offset: float) -> pin.Model:
    """Pinocchio's model of the MJCF, with the Base frame (Pinocchio reads no site of the body
    welded to the world) and the tcp frame `tcp_offset` along tool0's z."""
    model = pin.buildModelFromMJCF(str(MJCF_PATH))
    base_link = model.getFrameId("base_link")
    model.addFrame(pin.Frame("base", 0, base_link, pin.SE3(np.eye(3), np.array([0.0, 0.0, BASE_HEIGHT])),
                             pin.FrameType.OP_FRAME))
    tcp = model.frames[model.getFrameId("tcp")]
    tool0 = model.frames[model.getFrameId("tool0")].placement
    tcp.placement = tool0 * pin.SE3(np.eye(3), np.array([0.0, 0.0, tcp_offset]))
    model.frames[model.getFrameId("tcp")] = tcp
    return model
