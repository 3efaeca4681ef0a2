"""Where the gripper is when it executes a primitive: the poses of the gripper's bodies with the
tcp at the primitive's pose (for the viewers' gripper ghost). The tcp pose itself is the motion
planner's (`twin.motion.tool_down_pose`), so the ghost shows what the arm is asked to do."""

from __future__ import annotations

import mujoco
import numpy as np

from twin.description import JAW_CLOSED_GAP, JAW_TRAVEL
from twin.motion import DEFAULT_PARAMS, tool_down_pose
from twin.types import Primitive
from viewer.model_scene import ModelPose

PUSH_LENGTH = DEFAULT_PARAMS.push_length


def primitive_tcp_pose(primitive: Primitive) -> np.ndarray:
    """4x4 tcp pose at the primitive: pointing down, jaws closing along phi."""
    x, y, z = primitive.position
    return tool_down_pose(x, y, z, primitive.angle)


class GripperPlacer:
    """Poses of the tool's bodies (the tcp site's body and below) with the tcp at a primitive."""

    def __init__(self, pose: ModelPose) -> None:
        self._pose = pose
        self.bodies = sorted(pose.tool_bodies)

    def place(self, primitive: Primitive) -> tuple[np.ndarray, np.ndarray]:
        """(xpos, xquat) over all bodies of the model, moved for the tool's bodies, with the jaws
        open for a grasp and closed for a push."""
        gap = JAW_CLOSED_GAP + 2 * JAW_TRAVEL if primitive.kind == "grasp" else JAW_CLOSED_GAP
        self._pose.set_state(gripper_width=gap)
        tcp = self._pose.site_pose(self._pose.tcp_site)
        move = primitive_tcp_pose(primitive) @ np.linalg.inv(tcp)
        xpos = np.array(self._pose.data.xpos)
        xquat = np.array(self._pose.data.xquat)
        rotation = np.empty(4)
        mujoco.mju_mat2Quat(rotation, np.ascontiguousarray(move[:3, :3]).ravel())
        for body in self.bodies:
            xpos[body] = move[:3, :3] @ xpos[body] + move[:3, 3]
            mujoco.mju_mulQuat(xquat[body], rotation, np.array(xquat[body]))
        return xpos, xquat
