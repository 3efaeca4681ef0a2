"""Every plan runs in the twin before the real arm may execute it.

The twin here is the MuJoCo cell with no simulated objects: what stands on the real table is the
latest depth heightmap, loaded into a height field over the workspace. The plan's joint samples
(spaced as finely as the safety check's) are swept through the twin's kinematics and collision
detection. A link or the gripper body touching the table, the bin, or an object refuses the plan;
so do fingertips touching the table or the bin. Fingertips may touch objects: that is what pushing
and grasping do.
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.config import CellConfig
from twin.errors import SafetyError
from twin.motion import GripperSegment, MotionPlan, MoveSegment
from twin.sim.world import SimWorld, subtree_bodies
from twin.types import Heightmaps

SCENE_FIELD = "observed_scene"
MAX_SCENE_HEIGHT = 0.15  # m: the height field's full scale
CONTACT_MARGIN = 0.003  # m: closer than this counts as touching
JAW_BODIES = ("jaw_left_link", "jaw_right_link")
ROBOT_ROOT = "base_link"


def _add_scene_field(config: CellConfig, size: int):
    ws = config.workspace

    def extra_spec(spec: mujoco.MjSpec) -> None:
        half_x, half_y = (ws.x_max - ws.x_min) / 2, (ws.y_max - ws.y_min) / 2
        spec.add_hfield(name=SCENE_FIELD, nrow=size, ncol=size,
                        size=[half_x, half_y, MAX_SCENE_HEIGHT, 0.001], userdata=[0.0] * (size * size))
        spec.worldbody.add_geom(
            name=SCENE_FIELD, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=SCENE_FIELD,
            pos=[(ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2, ws.table_z],
            margin=CONTACT_MARGIN, rgba=[0.6, 0.6, 0.9, 0.5], group=1,
        )

    return extra_spec


class TwinPreview:
    """Sweeps motion plans through a twin of the cell that holds the observed scene."""

    def __init__(self, config: CellConfig) -> None:
        self.size = config.workspace.heightmap_size
        self.world = SimWorld(config, seed=0, extra_spec=_add_scene_field(config, self.size))
        model = self.world.model
        self._model, self._data = model, mujoco.MjData(model)
        self._field = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, SCENE_FIELD)
        self._field_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, SCENE_FIELD)
        jaws = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in JAW_BODIES}
        # the moving robot: its base stands on the table by design
        robot_bodies = subtree_bodies(model, ROBOT_ROOT) - {model.body(ROBOT_ROOT).id}
        self._robot_geoms = {g for g in range(model.ngeom) if model.geom_bodyid[g] in robot_bodies}
        self._jaw_geoms = {g for g in self._robot_geoms if model.geom_bodyid[g] in jaws}
        self._jaw_qpos = self.world.jaw_qpos_adr
        self._arm_qpos = self.world.arm_qpos_adr
        for g in range(model.ngeom):  # the margin everywhere the robot could touch the scene
            if g not in self._robot_geoms:
                model.geom_margin[g] = max(model.geom_margin[g], CONTACT_MARGIN)

    def update_scene(self, heightmaps: Heightmaps) -> None:
        """Load the observed depth heightmap (rows along y, columns along x, as the field's)."""
        depth = np.clip(heightmaps.depth, 0.0, MAX_SCENE_HEIGHT) / MAX_SCENE_HEIGHT
        if depth.shape != (self.size, self.size):
            raise SafetyError(f"heightmap shape {depth.shape}: the preview expects {self.size} x {self.size}")
        start = self._model.hfield_adr[self._field]
        self._model.hfield_data[start:start + depth.size] = depth.astype(np.float32).ravel()

    def check(self, plan: MotionPlan) -> None:
        """Raise SafetyError naming the segment and what would be hit; return None when clean."""
        jaw_open = True
        for segment in plan.segments:
            if isinstance(segment, GripperSegment):
                jaw_open = segment.action == "open"
                continue
            assert isinstance(segment, MoveSegment)
            for q in self._samples(segment.q):
                self._pose(q, jaw_open)
                collision = self._first_collision()
                if collision:
                    raise SafetyError(f"twin preview: in segment {segment.name!r} {collision}")

    @staticmethod
    def _samples(q: np.ndarray, max_step: float = 0.02) -> np.ndarray:
        samples = [q[:1]]
        for a, b in zip(q[:-1], q[1:], strict=True):
            count = max(1, int(np.ceil(np.max(np.abs(b - a)) / max_step)))
            samples.append(a + (b - a) * (np.arange(1, count + 1)[:, None] / count))
        return np.vstack(samples)

    def _pose(self, q: np.ndarray, jaw_open: bool) -> None:
        data = self._data
        data.qpos[self._arm_qpos] = q
        data.qpos[self._jaw_qpos] = 0.016 if jaw_open else 0.0
        mujoco.mj_fwdPosition(self._model, data)

    def _first_collision(self) -> str:
        model, data = self._model, self._data
        for contact in data.contact[: data.ncon]:
            g1, g2 = int(contact.geom1), int(contact.geom2)
            if (g1 in self._robot_geoms) == (g2 in self._robot_geoms):
                continue  # robot-robot pairs are the description's business; scene-scene never move
            robot, other = (g1, g2) if g1 in self._robot_geoms else (g2, g1)
            if other == self._field_geom and robot in self._jaw_geoms:
                continue  # fingertips on objects: pushing and grasping
            if contact.dist >= CONTACT_MARGIN:
                continue
            robot_body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[robot])
            what = "an object" if other == self._field_geom else (
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other) or "the scene")
            return f"{robot_body} would touch {what} ({contact.dist * 1000:.1f} mm)"
        return ""
