"""A MuJoCo model posed from joint states, and its bodies drawn as Viser scene nodes.

`ModelPose` owns a private MjData on the twin's model: a joint-state event sets its qpos (arm
joints, jaws, free objects) and `mj_kinematics` gives every body's pose, so the viewer never reads
the simulation's own MjData while physics steps it. `BodyNodes` puts each body's visible geoms
under one Viser frame, nested as the bodies are, and re-sends only the parts of a pose that changed.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import viser

from twin.config import CellConfig
from twin.description import JAW_CLOSED_GAP, JAW_JOINTS, JAW_TRAVEL, JOINT_NAMES, jaw_opening
from twin.events import JointStateColumns
from twin.poses import poses_to_free_qpos
from viewer.mjgeometry import find_by_suffix, subtree_bodies, visible_geom_meshes

POSE_TOLERANCE = 1e-5  # metres / quaternion units below which a body is not re-sent


def clipped_jaw_opening(gap: float) -> float:
    """Per-jaw slide (metres) for a measured jaw gap, clipped to the jaws' travel (a measured gap
    can sit a hair outside it while physics squeezes the jaws)."""
    return jaw_opening(float(np.clip(gap, JAW_CLOSED_GAP, JAW_CLOSED_GAP + 2 * JAW_TRAVEL)))


def pose_to_position_wxyz(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """4x4 transform -> (position (3,), quaternion wxyz (4,))."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3], dtype=float).ravel())
    return np.array(pose[:3, 3], dtype=float), quat


def position_wxyz_to_pose(position: np.ndarray, wxyz: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, np.asarray(wxyz, dtype=float))
    pose[:3, :3] = rotation.reshape(3, 3)
    pose[:3, 3] = position
    return pose


class ModelPose:
    """Joint state -> body poses on a private MjData of `model`."""

    def __init__(self, model: mujoco.MjModel, initial_qpos: np.ndarray | None = None) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        if initial_qpos is not None and initial_qpos.shape == self.data.qpos.shape:
            self.data.qpos[:] = initial_qpos
        self.base_body = find_by_suffix(model, mujoco.mjtObj.mjOBJ_BODY, "base_link")
        self.robot_bodies = subtree_bodies(model, self.base_body) if self.base_body >= 0 else set()
        self.arm_qpos = self._joint_qpos(JOINT_NAMES)
        self.jaw_qpos = self._joint_qpos(JAW_JOINTS)
        tcp = find_by_suffix(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self.tcp_site = tcp
        self.tool_bodies = subtree_bodies(model, int(model.site_bodyid[tcp])) if tcp >= 0 else set()
        self.free_bodies = {}  # body id -> qpos address of its free joint
        for joint in range(model.njnt):
            if model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_FREE:
                self.free_bodies[int(model.jnt_bodyid[joint])] = int(model.jnt_qposadr[joint])
        self._body_by_name = {
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body): body for body in self.free_bodies
        }
        mujoco.mj_kinematics(model, self.data)

    def _joint_qpos(self, names: tuple[str, ...]) -> np.ndarray:
        ids = [find_by_suffix(self.model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in names]
        return np.array([self.model.jnt_qposadr[j] for j in ids if j >= 0], dtype=int)

    def object_body(self, name: str) -> int:
        """Body id of a free object named `name` (exactly, or with a model prefix), or -1."""
        if name in self._body_by_name:
            return self._body_by_name[name]
        for body_name, body in self._body_by_name.items():
            if body_name and body_name.endswith(name) and body_name[-len(name) - 1] in "/_:":
                return body
        return -1

    def set_state(
        self,
        joints: np.ndarray | None = None,
        gripper_width: float | None = None,
        object_poses: dict[str, np.ndarray] | None = None,
    ) -> None:
        """Set what is given (arm joints in radians, jaw gap in metres, object 4x4 poses) and
        recompute every body pose."""
        names = tuple(object_poses or ())
        poses = np.asarray([[object_poses[name] for name in names]], dtype=float).reshape(1, -1, 4, 4)
        self._fill_qpos(self.data.qpos[None],  # a view: one row, written in place
                        None if joints is None else np.asarray(joints, dtype=float)[None],
                        None if gripper_width is None else np.array([gripper_width], dtype=float),
                        names, poses)
        mujoco.mj_kinematics(self.model, self.data)

    def _fill_qpos(self, qpos: np.ndarray, joints: np.ndarray | None, gaps: np.ndarray | None,
                   names: tuple[str, ...], poses: np.ndarray) -> None:
        """Write what is given of a run of states into `qpos` (states, nq), row by row: arm joints
        (states, 6), jaw gaps (states,), the named objects' 4x4 poses (states, objects, 4, 4)."""
        if joints is not None and self.arm_qpos.size:
            qpos[:, self.arm_qpos] = joints[:, : self.arm_qpos.size]
        if gaps is not None and self.jaw_qpos.size:
            unique, where = np.unique(gaps, return_inverse=True)  # the jaws mostly hold still
            openings = np.array([clipped_jaw_opening(gap) for gap in unique])
            qpos[:, self.jaw_qpos] = openings[where.ravel()][:, None]
        objects = poses_to_free_qpos(poses)
        for column, name in enumerate(names):
            body = self.object_body(name)
            if body >= 0:
                adr = self.free_bodies[body]
                qpos[:, adr : adr + 7] = objects[:, column]

    def poses_through(self, states: JointStateColumns, bodies: np.ndarray) -> np.ndarray:
        """(states, bodies, 7) poses (xyz, wxyz) of `bodies` at each of a run of joint states: what
        `set_state` then the body poses would give state by state, with the qpos of the whole run
        made at once (state by state, a recording's ~120 states an action cost ~5 ms). The last
        state stays set."""
        count = len(states.times)
        qpos = np.tile(self.data.qpos, (count, 1))
        self._fill_qpos(qpos, states.measured, states.gripper_widths, states.object_names,
                        states.object_poses)
        poses = np.empty((count, self.model.nbody, 7))
        model, data = self.model, self.data
        xpos, xquat, state = data.xpos, data.xquat, data.qpos  # views taken once: each access makes one
        for row in range(count):
            state[:] = qpos[row]
            mujoco.mj_kinematics(model, data)
            poses[row, :, :3] = xpos
            poses[row, :, 3:] = xquat
        return poses[:, bodies]

    def body_pose(self, body: int) -> np.ndarray:
        return position_wxyz_to_pose(self.data.xpos[body], self.data.xquat[body])

    def site_pose(self, site: int) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = self.data.site_xmat[site].reshape(3, 3)
        pose[:3, 3] = self.data.site_xpos[site]
        return pose


def _node_name(model: mujoco.MjModel, body: int) -> str:
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body_{body}"
    return name.replace("/", "_") if body else "world"


class BodyNodes:
    """The visible geoms of some bodies of a model as Viser meshes under one frame per body.

    A body's frame hangs under the frame of its nearest drawn ancestor and holds its pose relative
    to it, so a revolute joint re-sends one orientation and a slide one position: about half the
    messages of world poses, and each message costs the viewer's process ~0.1 ms to send.
    """

    def __init__(
        self,
        scene: viser.SceneApi,
        root: str,
        model: mujoco.MjModel,
        bodies: set[int] | None = None,
        color: tuple[int, int, int] | None = None,
        opacity: float | None = None,
    ) -> None:
        self.root = root
        self.frames: dict[int, viser.FrameHandle] = {}  # in body order: parents before children
        self.anchors: dict[int, int] = {}  # body -> its nearest drawn ancestor (-1: the root frame)
        self.messages = 0  # positions and orientations sent since the nodes were made
        self._root = scene.add_frame(root, show_axes=False)
        self._meshes: list[viser.MeshHandle] = []
        meshes = visible_geom_meshes(model, bodies)
        for body in sorted({mesh.body_id for mesh in meshes}):
            anchor = int(model.body_parentid[body]) if body else -1
            while anchor > 0 and anchor not in self.frames:
                anchor = int(model.body_parentid[anchor])
            anchor = anchor if anchor in self.frames else -1
            parent = self.frames[anchor].name if anchor >= 0 else root
            self.anchors[body] = anchor
            self.frames[body] = scene.add_frame(f"{parent}/{_node_name(model, body)}", show_axes=False)
        self._frame_list = list(self.frames.values())  # in the order of the arrays below
        self._bodies = np.fromiter(self.frames, dtype=int, count=len(self.frames))
        self._anchors = np.array([self.anchors[body] for body in self.frames], dtype=int)
        self._sent_positions = np.full((len(self.frames), 3), np.inf)  # as last sent, in body order
        self._sent_wxyz = np.full((len(self.frames), 4), np.inf)
        for mesh in meshes:
            frame = self.frames[mesh.body_id]
            rgb = tuple(int(round(255 * c)) for c in mesh.rgba[:3])
            alpha = mesh.rgba[3] if opacity is None else opacity * mesh.rgba[3]
            handle = scene.add_mesh_simple(
                f"{frame.name}/{mesh.name.replace('/', '_')}",
                mesh.vertices,
                mesh.faces,
                color=color or rgb,
                opacity=None if alpha >= 0.999 else float(alpha),
                position=mesh.position,
                wxyz=mesh.wxyz,
                cast_shadow=opacity is None,
                receive_shadow=opacity is None,
            )
            self._meshes.append(handle)

    def update(self, xpos: np.ndarray, xquat: np.ndarray) -> int:
        """Move the frames to these body poses (world frame); returns how many bodies were re-sent.
        The relative poses and what changed are found for all bodies at once: per body in Python
        this was a third of a redraw's CPU."""
        positions, wxyz = relative_poses(xpos, xquat, self._anchors, self._bodies)
        moved = np.max(np.abs(positions - self._sent_positions), axis=1) >= POSE_TOLERANCE
        turned = np.max(np.abs(wxyz - self._sent_wxyz), axis=1) >= POSE_TOLERANCE
        for index in np.flatnonzero(moved):
            self._frame_list[index].position = positions[index]
        for index in np.flatnonzero(turned):
            self._frame_list[index].wxyz = wxyz[index]
        self._sent_positions[moved] = positions[moved]
        self._sent_wxyz[turned] = wxyz[turned]
        self.messages += int(moved.sum()) + int(turned.sum())
        return int(np.count_nonzero(moved | turned))

    @property
    def visible(self) -> bool:
        return self._root.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._root.visible = value

    def set_color(self, color: tuple[int, int, int]) -> None:
        for mesh in self._meshes:
            mesh.color = color

    def remove(self) -> None:
        for handle in [*self._meshes, *reversed(self.frames.values()), self._root]:  # children first
            handle.remove()


def relative_poses(
    xpos: np.ndarray, xquat: np.ndarray, anchors: np.ndarray, bodies: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each body's position and wxyz in its anchor's frame (anchor -1: the world's), for all at once:
    p = conj(q_a) (x_b - x_a) q_a, q = conj(q_a) q_b, with MuJoCo's unit wxyz quaternions."""
    rooted = anchors < 0
    anchor = np.where(rooted, 0, anchors)
    inverse = xquat[anchor] * np.array([1.0, -1.0, -1.0, -1.0])
    inverse[rooted] = (1.0, 0.0, 0.0, 0.0)
    offset = xpos[bodies] - np.where(rooted[:, None], 0.0, xpos[anchor])
    w, u = inverse[:, :1], inverse[:, 1:]
    twice_cross = 2.0 * _cross(u, offset)
    positions = offset + w * twice_cross + _cross(u, twice_cross)
    return positions, _quaternion_products(inverse, xquat[bodies])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (np.cross costs ~4x more on a few rows)."""
    return a[:, [1, 2, 0]] * b[:, [2, 0, 1]] - a[:, [2, 0, 1]] * b[:, [1, 2, 0]]


def _quaternion_products(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton products a * b of (N, 4) wxyz quaternions."""
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=1)


def drawable_model(world: Any, config: CellConfig) -> tuple[mujoco.MjModel, np.ndarray | None]:
    """The model to draw: the SimWorld's (objects, table, bin included), or in real mode the robot
    from twin.description with its base_link at the table top."""
    if world is not None:
        model, data = world.model, world.data
        qpos = np.array(data.qpos) if data.qpos.shape[0] == model.nq else None
        return model, qpos
    from twin.description import robot_spec

    spec = mujoco.MjSpec()
    frame = spec.worldbody.add_frame(pos=[0.0, 0.0, config.workspace.table_z])
    frame.attach_body(robot_spec(config.robot.tcp_offset).body("base_link"), "robot/", "")
    return spec.compile(), None
