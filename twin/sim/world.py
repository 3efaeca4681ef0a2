"""The simulated cell: table, marked workspace, bin, the RA605 + XEG-32, the D415 and the objects.

MuJoCo's world frame is the HIWIN Base frame, so positions read from the simulation need no
transform; the robot's base_link (mounting face) sits on the table top at Base z = -0.375.
Every placement comes from the cell config. A new scene (`reset`) recompiles the model with that
scene's objects, so `world.model` / `world.data` are new objects after each reset: hold the world,
not its model. The arm's joints come first in qpos, so `arm_qpos_adr` never changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.config import CellConfig
from twin.description import ARM_ACTUATORS, GRIPPER_ACTUATOR, JAW_JOINTS, JOINT_NAMES, robot_spec
from twin.scenarios import Scenario, get_scenario
from twin.sim.arrangements import load_arrangement
from twin.sim.objects import ObjectSpec, add_object

TIMESTEP = 0.002
TABLE_THICKNESS = 0.04
TABLE_MARGIN = 0.45  # table extends this far beyond the workspace, the robot and the bin
TABLE_RGBA = (0.62, 0.61, 0.58, 1.0)
TABLE_FRICTION = (0.4, 0.002, 0.0001)
TAPE_WIDTH = 0.008  # black tape marking the workspace, laid just outside its edges
TAPE_THICKNESS = 0.0003
BIN_WALL = 0.005
BIN_RGBA = (0.25, 0.3, 0.4, 1.0)
SETTLE_LINEAR_SPEED = 1e-3  # m/s: below this every object counts as at rest
SETTLE_ANGULAR_SPEED = 1e-2  # rad/s
ROLLING_NUDGE_SCALE = 1 / 3  # rolling loses far less than sliding: nudge lying cylinders gentler
SPAWN_MARGIN = 0.03  # random objects are dropped at least this far inside the workspace edges
OPENCV_TO_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look along -z with y up

ExtraSpec = Callable[[mujoco.MjSpec], None]


@dataclass(frozen=True)
class Placement:
    """Where an object starts: position (world) and orientation (w, x, y, z quaternion)."""

    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by `yaw` radians about +z."""
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


def _add_table(spec: mujoco.MjSpec, config: CellConfig) -> None:
    ws, bin_cfg = config.workspace, config.bin
    x_lo = min(ws.x_min, bin_cfg.center[0] - bin_cfg.size[0] / 2, 0.0) - TABLE_MARGIN / 2
    x_hi = max(ws.x_max, bin_cfg.center[0] + bin_cfg.size[0] / 2, 0.0) + TABLE_MARGIN / 2
    y_lo = min(ws.y_min, bin_cfg.center[1] - bin_cfg.size[1] / 2, 0.0) - TABLE_MARGIN / 2
    y_hi = max(ws.y_max, bin_cfg.center[1] + bin_cfg.size[1] / 2, 0.0) + TABLE_MARGIN / 2
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[(x_hi - x_lo) / 2, (y_hi - y_lo) / 2, TABLE_THICKNESS / 2],
        pos=[(x_hi + x_lo) / 2, (y_hi + y_lo) / 2, ws.table_z - TABLE_THICKNESS / 2],
        rgba=list(TABLE_RGBA), friction=list(TABLE_FRICTION), condim=3,
    )
    # Tape around the workspace: visual only (no contacts), laid outside the square it marks.
    cx, cy = (ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2
    half_x = (ws.x_max - ws.x_min) / 2 + TAPE_WIDTH
    half_y = (ws.y_max - ws.y_min) / 2 + TAPE_WIDTH
    z = ws.table_z + TAPE_THICKNESS / 2
    strips = {
        "tape_south": ([cx, ws.y_min - TAPE_WIDTH / 2, z], [half_x, TAPE_WIDTH / 2]),
        "tape_north": ([cx, ws.y_max + TAPE_WIDTH / 2, z], [half_x, TAPE_WIDTH / 2]),
        "tape_west": ([ws.x_min - TAPE_WIDTH / 2, cy, z], [TAPE_WIDTH / 2, half_y]),
        "tape_east": ([ws.x_max + TAPE_WIDTH / 2, cy, z], [TAPE_WIDTH / 2, half_y]),
    }
    for name, (pos, half) in strips.items():
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[*half, TAPE_THICKNESS / 2],
                                pos=pos, rgba=[0.05, 0.05, 0.05, 1.0], contype=0, conaffinity=0, group=1)


def _add_bin(spec: mujoco.MjSpec, config: CellConfig) -> None:
    (bx, by), (sx, sy), height = config.bin.center, config.bin.size, config.bin.wall_height
    z0 = config.workspace.table_z
    body = spec.worldbody.add_body(name="bin", pos=[bx, by, z0])
    box = mujoco.mjtGeom.mjGEOM_BOX
    common = dict(type=box, rgba=list(BIN_RGBA), friction=list(TABLE_FRICTION))
    body.add_geom(name="bin/floor", size=[sx / 2, sy / 2, BIN_WALL / 2], pos=[0, 0, BIN_WALL / 2], **common)
    for side in (-1, 1):
        body.add_geom(name=f"bin/wall_x{side:+d}", size=[BIN_WALL / 2, sy / 2, height / 2],
                      pos=[side * (sx - BIN_WALL) / 2, 0, height / 2], **common)
        body.add_geom(name=f"bin/wall_y{side:+d}", size=[sx / 2, BIN_WALL / 2, height / 2],
                      pos=[0, side * (sy - BIN_WALL) / 2, height / 2], **common)


def _add_camera(spec: mujoco.MjSpec, config: CellConfig) -> None:
    """The D415 colour camera with the configured pinhole intrinsics.

    MuJoCo's image coordinates put the optical axis between pixels when the principal point is
    centred; OpenCV's cx is a pixel centre. The half-pixel shift below makes a rendered image obey
    the config's (OpenCV) intrinsics exactly, which the ray-cast renderer also follows.
    """
    cam = config.camera
    rot = config.camera.pose[:3, :3] @ OPENCV_TO_MUJOCO_CAMERA
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.flatten())
    pixel = 1e-5  # nominal pixel pitch: MuJoCo needs a sensor size; only ratios matter
    camera = spec.worldbody.add_camera(name="d415", pos=list(cam.position), quat=list(quat))
    camera.resolution = [cam.width, cam.height]
    camera.sensor_size = [cam.width * pixel, cam.height * pixel]
    camera.focal_pixel = [cam.fx, cam.fy]
    camera.principal_pixel = [cam.width / 2 - (cam.cx + 0.5), cam.height / 2 - (cam.cy + 0.5)]


def _add_lights(spec: mujoco.MjSpec, config: CellConfig) -> None:
    ws = config.workspace
    centre = [(ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2]
    # Directional (even over the table, like diffuse ceiling light), no shadows (speed).
    spec.worldbody.add_light(name="ceiling", pos=[centre[0], centre[1], ws.table_z + 2.0], dir=[0, 0, -1],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.6, 0.6, 0.6],
                             specular=[0.1, 0.1, 0.1], castshadow=False)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]


def subtree_bodies(model: mujoco.MjModel, root: str) -> set[int]:
    """Ids of body `root` and every body below it (e.g. the robot: root "base_link")."""
    root_id = model.body(root).id
    bodies = {root_id}
    for body in range(root_id + 1, model.nbody):  # MuJoCo numbers a parent before its children
        if int(model.body_parentid[body]) in bodies:
            bodies.add(body)
    return bodies


def build_cell_spec(
    config: CellConfig,
    objects: list[tuple[str, ObjectSpec, Placement]] = (),
    extra_spec: ExtraSpec | None = None,
) -> mujoco.MjSpec:
    """The whole cell as an MjSpec: options, table, bin, robot, camera, lights, objects."""
    # The robot's spec is the root (attaching it would prefix its names): its joints then lead
    # qpos whatever the objects are, and its names stay those of twin.description.
    spec = robot_spec(config.robot.tcp_offset)
    for key in list(spec.keys):
        spec.delete(key)  # a keyframe's qpos would no longer match once objects are added
    spec.body("base_link").pos = [0.0, 0.0, config.workspace.table_z]
    spec.modelname = "twin_cell"
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # better grasp friction (as in MuJoCo Menagerie)
    spec.option.impratio = 10.0
    spec.visual.global_.offwidth = max(640, config.camera.width)
    spec.visual.global_.offheight = max(480, config.camera.height)
    # No multisampling: colour and depth then come from the same pixel centre (a multisampled
    # depth buffer resolves to one off-centre sample, shifting silhouettes), and it renders faster.
    spec.visual.quality.offsamples = 0
    # Depth precision comes from the near plane: 1 cm with a 2 m extent, far plane at 10 m.
    spec.stat.extent = 2.0
    spec.visual.map.znear = 0.005
    spec.visual.map.zfar = 5.0
    _add_table(spec, config)
    _add_bin(spec, config)
    _add_camera(spec, config)
    _add_lights(spec, config)
    for name, obj, placement in objects:
        add_object(spec, name, obj, np.array(placement.pos), np.array(placement.quat))
    if extra_spec is not None:
        extra_spec(spec)
    return spec


class SimWorld:
    """The MuJoCo cell. `reset(scenario, seed)` builds a scene; the arm then moves only through its
    actuators (twin.sim.arm); objects only through physics (`step`, `settle`, `perturb`)."""

    def __init__(self, config: CellConfig, seed: int = 0, extra_spec: ExtraSpec | None = None) -> None:
        self.config = config
        self.seed = seed
        self.extra_spec = extra_spec
        self.scenario: Scenario | None = None
        self.objects: dict[str, ObjectSpec] = {}
        self._compile([])

    # -- building -------------------------------------------------------------------------------
    def _compile(self, objects: list[tuple[str, ObjectSpec, Placement]]) -> None:
        self.spec = build_cell_spec(self.config, objects, self.extra_spec)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.objects = {name: obj for name, obj, _ in objects}
        self._index_joints()
        self.park_arm()
        mujoco.mj_forward(self.model, self.data)

    def _index_joints(self) -> None:
        m = self.model
        joints = [m.joint(name) for name in JOINT_NAMES]
        self.arm_joint_ids = np.array([j.id for j in joints], dtype=int)
        self.arm_qpos_adr = np.array([m.jnt_qposadr[j.id] for j in joints], dtype=int)
        self.arm_dof_adr = np.array([m.jnt_dofadr[j.id] for j in joints], dtype=int)
        self.arm_actuator_ids = np.array([m.actuator(name).id for name in ARM_ACTUATORS], dtype=int)
        self.gripper_actuator_id = m.actuator(GRIPPER_ACTUATOR).id
        self.jaw_qpos_adr = np.array([m.jnt_qposadr[m.joint(n).id] for n in JAW_JOINTS])
        self.object_body_ids = {name: m.body(name).id for name in self.objects}
        self.object_qpos_adr = {name: m.jnt_qposadr[m.joint(f"{name}/free").id] for name in self.objects}
        self.object_dof_adr = {name: m.jnt_dofadr[m.joint(f"{name}/free").id] for name in self.objects}
        self.camera_id = m.camera("d415").id

    def park_arm(self) -> None:
        """Put the arm at the configured park joints with the jaws open, state and targets alike
        (scene construction only: afterwards the arm moves by its actuators)."""
        park = np.radians(self.config.robot.park_deg)
        self.data.qpos[self.arm_qpos_adr] = park
        self.data.qvel[self.arm_dof_adr] = 0.0
        self.data.ctrl[self.arm_actuator_ids] = park
        jaw_open = float(self.model.actuator_ctrlrange[self.gripper_actuator_id][1])
        self.data.qpos[self.jaw_qpos_adr] = jaw_open
        self.data.ctrl[self.gripper_actuator_id] = jaw_open

    # -- scenes ---------------------------------------------------------------------------------
    def reset(self, scenario: Scenario | str | None = None, seed: int | None = None) -> None:
        """Build a new scene: `scenario` is a twin.scenarios.Scenario or its name (default
        static-medium); the same scenario and seed give the same scene, bit for bit."""
        if scenario is None or isinstance(scenario, str):
            scenario = get_scenario(scenario or "static-medium")
        seed = self.seed if seed is None else seed
        rng = np.random.default_rng(seed)
        self.scenario = scenario
        if scenario.arrangement is not None:
            items = self._arranged(scenario.arrangement)
            self._compile(items)
            self.settle(max_time=1.0)
        else:
            objects = scenario.draw_objects(rng)
            names = [f"obj_{i:02d}" for i in range(len(objects))]
            placements = self._drop_placements(objects, rng)
            self._compile(list(zip(names, objects, placements, strict=True)))
            self.settle(max_time=3.0)  # a block leaning on another can rock for a while
            self._redrop_escaped(rng)

    def _arranged(self, arrangement_name: str) -> list[tuple[str, ObjectSpec, Placement]]:
        arrangement = load_arrangement(arrangement_name, self.config.workspace.bounds)
        table_z = self.config.workspace.table_z
        items = []
        for i, item in enumerate(arrangement.objects):
            z = table_z + item.object.extents[2] / 2 + 0.0005
            items.append((f"obj_{i:02d}", item.object, Placement((item.x, item.y, z), yaw_quat(item.yaw))))
        return items

    def _spawn_xy(self, rng: np.random.Generator) -> tuple[float, float]:
        ws = self.config.workspace
        return (float(rng.uniform(ws.x_min + SPAWN_MARGIN, ws.x_max - SPAWN_MARGIN)),
                float(rng.uniform(ws.y_min + SPAWN_MARGIN, ws.y_max - SPAWN_MARGIN)))

    def _drop_placements(self, objects: list[ObjectSpec], rng: np.random.Generator) -> list[Placement]:
        """Random poses a little above the table: footprints (as circles) never overlap within a
        layer; an object that finds no room goes to a layer 4.5 cm higher and falls onto the rest."""
        taken: list[tuple[float, float, float, int]] = []
        placements = []
        for obj in objects:
            ex, ey, ez = obj.extents
            radius = 0.5 * float(np.hypot(ex, ey))
            layer = 0
            while True:
                for _ in range(40):
                    x, y = self._spawn_xy(rng)
                    if all(np.hypot(x - tx, y - ty) > radius + tr + 0.002
                           for tx, ty, tr, tl in taken if tl == layer):
                        break
                else:
                    layer += 1
                    continue
                break
            taken.append((x, y, radius, layer))
            z = self.config.workspace.table_z + ez / 2 + 0.003 + 0.045 * layer
            placements.append(Placement((x, y, z), yaw_quat(float(rng.uniform(-np.pi, np.pi)))))
        return placements

    def _redrop_escaped(self, rng: np.random.Generator, rounds: int = 5) -> None:
        """Objects that bounced or rolled out of the workspace while settling are dropped again
        (part of building the scene, as a person re-placing a block would)."""
        for _ in range(rounds):
            escaped = [n for n in self.object_names if n not in self.objects_in_workspace()]
            if not escaped:
                return
            for name in escaped:
                x, y = self._spawn_xy(rng)
                adr, dof = self.object_qpos_adr[name], self.object_dof_adr[name]
                z = self.config.workspace.table_z + 0.06
                self.data.qpos[adr:adr + 7] = [x, y, z, *yaw_quat(float(rng.uniform(-np.pi, np.pi)))]
                self.data.qvel[dof:dof + 6] = 0.0
            mujoco.mj_forward(self.model, self.data)
            self.settle(max_time=2.0)

    # -- physics --------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance the physics n timesteps with the current actuator targets."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    def objects_at_rest(self) -> bool:
        for dof in self.object_dof_adr.values():
            qvel = self.data.qvel[dof:dof + 6]
            if np.abs(qvel[:3]).max() > SETTLE_LINEAR_SPEED or np.abs(qvel[3:]).max() > SETTLE_ANGULAR_SPEED:
                return False
        return True

    def settle(self, max_time: float = 1.0, check_every: int = 10) -> float:
        """Step until every object is at rest on two checks in a row, or max_time simulated seconds
        passed; returns the simulated time spent."""
        start = self.data.time
        calm = 0
        while self.data.time - start < max_time and calm < 2:
            self.step(check_every)
            calm = calm + 1 if self.objects_at_rest() else 0
        return float(self.data.time - start)

    def _snapshot(self) -> np.ndarray:
        state = np.empty(mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
        mujoco.mj_getState(self.model, self.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        return state

    def _restore(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.model, self.data)

    def perturb(self, rng: np.random.Generator, probability: float | None = None,
                speed: tuple[float, float] | None = None, attempts: int = 5) -> list[str]:
        """Nudge objects between actions (dynamic scenarios): each object in the workspace is, with
        `probability`, given a horizontal velocity of `speed` m/s (lying cylinders a third of it,
        across their axis, so they roll), then the physics runs until all rest. A draw that would
        push an object out of the workspace is undone and drawn again. Returns the names nudged."""
        if self.scenario is None and (probability is None or speed is None):
            return []  # no scene yet: nothing to nudge
        probability = self.scenario.perturb_probability if probability is None else probability
        speed = self.scenario.perturb_speed if speed is None else speed
        inside = self.objects_in_workspace()
        if probability <= 0.0 or not inside:
            return []
        before = self._snapshot()
        for _ in range(attempts):
            chosen = [n for n in inside if rng.uniform() < probability]
            for name in chosen:
                dof = self.object_dof_adr[name]
                heading = float(rng.uniform(-np.pi, np.pi))
                obj = self.objects[name]
                v = float(rng.uniform(*speed))
                if obj.shape == "cylinder" and obj.lying:
                    axis = self.data.xmat[self.object_body_ids[name]].reshape(3, 3)[:, 0]
                    heading = float(np.arctan2(axis[1], axis[0])) + np.pi / 2 * rng.choice([-1, 1])
                    v *= ROLLING_NUDGE_SCALE
                self.data.qvel[dof:dof + 3] = [v * np.cos(heading), v * np.sin(heading), 0.0]
            self.settle(max_time=2.0)
            if set(inside) <= set(self.objects_in_workspace()):
                return chosen
            self._restore(before)
        return []

    # -- queries --------------------------------------------------------------------------------
    @property
    def object_names(self) -> list[str]:
        return list(self.objects)

    def object_poses(self) -> dict[str, np.ndarray]:
        """Each object's body pose (4x4, world == Base frame). One gather for all of them: a live
        viewer asks for them with every joint state, on the loop's thread."""
        bodies = list(self.object_body_ids.values())
        poses = np.zeros((len(bodies), 4, 4))
        poses[:, :3, :3] = self.data.xmat[bodies].reshape(-1, 3, 3)
        poses[:, :3, 3] = self.data.xpos[bodies]
        poses[:, 3, 3] = 1.0
        return dict(zip(self.object_body_ids, poses, strict=True))

    def _positions(self) -> dict[str, np.ndarray]:
        return {name: self.data.xpos[body].copy() for name, body in self.object_body_ids.items()}

    def _in_bin(self, p: np.ndarray) -> bool:
        # no upper bound: the last objects of a big scene rest on the pile, above the wall tops
        (bx, by), (sx, sy) = self.config.bin.center, self.config.bin.size
        return abs(p[0] - bx) <= sx / 2 and abs(p[1] - by) <= sy / 2 and p[2] > self.config.workspace.table_z

    def objects_in_workspace(self) -> list[str]:
        """Objects whose centre is over the workspace square, not below the table top."""
        ws = self.config.workspace
        return [n for n, p in self._positions().items()
                if ws.x_min <= p[0] <= ws.x_max and ws.y_min <= p[1] <= ws.y_max and p[2] > ws.table_z]

    def objects_in_bin(self) -> list[str]:
        """Objects whose centre lies over the bin's floor (in it, or on the pile in it)."""
        return [n for n, p in self._positions().items() if self._in_bin(p)]

    def objects_out_of_bounds(self) -> list[str]:
        """Objects that left the workspace without landing in the bin (fell, rolled away)."""
        inside, binned = set(self.objects_in_workspace()), set(self.objects_in_bin())
        return [n for n in self.object_names if n not in inside and n not in binned]

    @property
    def camera_pose(self) -> np.ndarray:
        """The true camera pose: 4x4 OpenCV optical frame (z forward, x right, y down) -> Base."""
        pose = np.eye(4)
        pose[:3, :3] = self.data.cam_xmat[self.camera_id].reshape(3, 3) @ OPENCV_TO_MUJOCO_CAMERA
        pose[:3, 3] = self.data.cam_xpos[self.camera_id]
        return pose

    @property
    def time(self) -> float:
        return float(self.data.time)
