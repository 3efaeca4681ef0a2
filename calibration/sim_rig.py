"""The calibration rig in the twin: the MuJoCo cell with a textured ChArUco board on the gripper, a
camera at a pose the routine is not told, and realistic errors on every measurement.

What the routine gets is what it would get on the real cell: the configured (nominal) camera pose,
joint readings with encoder noise, noisy colour images, depth with the D415 noise model, and a
kinematic model whose tool offset is slightly wrong. The truth (camera pose, board mount) stays here,
for scoring only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from calibration.board import BoardSpec, TableMarker, board_image
from calibration.pose_plan import nominal_board_mount
from calibration.transforms import make_pose, perturb
from twin.config import CellConfig
from twin.kinematics import Kinematics
from twin.types import RGBDFrame

BOARD_BODY = "calibration_board"
TABLE_MARKER = "touch_marker"
MARKER_SHEET = 0.001  # thickness of the printed marker sheet lying on the table
TEXTURE_PIXELS_PER_SQUARE = 100
BOARD_MARGIN_SQUARES = 0.5  # white border around the chequered area, as on a printed board
PLATE_HALF_THICKNESS = 0.0015


@dataclass(frozen=True)
class SimErrors:
    """Standard deviations of the errors the twin injects (all drawn from the run's seed)."""

    camera_position_m: float = 0.02  # true camera vs the configured pose, per axis
    camera_rotation_deg: float = 2.0  # per axis
    mount_position_m: float = 0.002  # board glued off its nominal place on the gripper
    mount_rotation_deg: float = 1.0
    image_noise: float = 2.0  # grey levels, per pixel and channel
    encoder_noise_deg: float = 0.003  # per joint reading
    encoder_resolution_deg: float = 360.0 / 2**17  # 17-bit absolute encoders
    tool_offset_m: float = 0.003  # error of the tcp offset the routine's kinematics is given
    # Joint zero offsets (mastering errors), per joint. 0 by default: the twin's arm then matches the
    # kinematic model exactly, which a real arm never does; the bench also runs with them on.
    joint_zero_deg: float = 0.0
    depth_noise: bool = True  # the D415 model from twin.perception.depth_noise


def _add_texture(spec: mujoco.MjSpec, name: str, grey: np.ndarray) -> str:
    """A 2D texture and a matte material showing the grey image; returns the material's name."""
    rgb = np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))
    texture = spec.add_texture(
        name=f"{name}/texture",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=rgb.shape[1],
        height=rgb.shape[0],
        nchannel=3,
    )
    texture.data = rgb.tobytes()
    material = spec.add_material(
        name=f"{name}/material", texuniform=False, texrepeat=[1, 1], specular=0.0, shininess=0.0
    )
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}/texture"
    return f"{name}/material"


def add_table_marker(spec: mujoco.MjSpec, centre: np.ndarray, marker: TableMarker) -> None:
    """A printed ArUco marker lying on the table (a 1 mm sheet with a white quiet zone), centred at
    `centre` (Base frame, on the table top): the target of the touch test."""
    cells = 4 + 2  # DICT_4X4 bits plus the black border
    pixels = 20 * cells
    image = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary)),
        marker.marker_id,
        pixels,
        borderBits=1,
    )
    quiet = pixels // cells
    sheet = cv2.copyMakeBorder(image, quiet, quiet, quiet, quiet, cv2.BORDER_CONSTANT, value=255)
    material = _add_texture(spec, TABLE_MARKER, sheet)
    half = marker.size / 2 * sheet.shape[0] / pixels
    spec.worldbody.add_geom(
        name=TABLE_MARKER,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half, half, 0.0005],
        pos=[centre[0], centre[1], centre[2] + 0.0005],
        material=material,
        contype=0,
        conaffinity=0,
        group=2,
    )


def add_board_body(spec: mujoco.MjSpec, board: BoardSpec, flange_from_board: np.ndarray) -> None:
    """A thin plate on link_6 (the flange frame) whose +z face shows the printed board. It collides
    like the arm's own geometry, so the twin check sees a plate that would hit the table or a link.

    MuJoCo maps a 2D texture onto a box face with the image's first row at the face's +y edge, so the
    OpenCV board frame sits at (-w/2, +h/2, top) of the geom with axes (x, -y, -z)."""
    material = _add_texture(
        spec, BOARD_BODY, board_image(board, TEXTURE_PIXELS_PER_SQUARE, BOARD_MARGIN_SQUARES)
    )
    width, height = board.size
    margin = BOARD_MARGIN_SQUARES * board.square_length
    geom_from_board = make_pose(np.diag([1.0, -1.0, -1.0]), [-width / 2, height / 2, PLATE_HALF_THICKNESS])
    flange_from_geom = flange_from_board @ np.linalg.inv(geom_from_board)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, flange_from_geom[:3, :3].flatten())
    body = spec.body("link_6").add_body(
        name=BOARD_BODY, pos=flange_from_geom[:3, 3].tolist(), quat=quat.tolist()
    )
    body.add_geom(
        name=f"{BOARD_BODY}/plate",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[width / 2 + margin, height / 2 + margin, PLATE_HALF_THICKNESS],
        material=material,
        contype=0,
        conaffinity=0,
        group=2,
        mass=0.03,
    )


class EncoderNoiseRobot:
    """A Robot seen through imperfect encoders: readings carry noise and quantisation, and a fixed
    per-joint zero offset (a mastering error) that commands share, as on a real controller."""

    def __init__(
        self,
        robot,
        noise_deg: float,
        resolution_deg: float,
        seed: int,
        zero_offsets_deg: np.ndarray | None = None,
    ) -> None:
        self.robot = robot
        self.noise = np.radians(noise_deg)
        self.resolution = np.radians(resolution_deg)
        self.offsets = np.radians(np.zeros(6) if zero_offsets_deg is None else np.asarray(zero_offsets_deg))
        self.rng = np.random.default_rng(seed)

    def joint_positions(self) -> np.ndarray:
        q = self.robot.joint_positions() + self.offsets + self.rng.normal(0.0, self.noise, 6)
        return np.round(q / self.resolution) * self.resolution if self.resolution > 0 else q

    def follow_trajectory(self, times: np.ndarray, positions: np.ndarray) -> None:
        self.robot.follow_trajectory(times, np.asarray(positions, dtype=float) - self.offsets)

    def stop(self) -> None:
        self.robot.stop()

    def gripper_open(self) -> None:
        self.robot.gripper_open()

    def gripper_close(self, force: float = 1.0) -> float:
        return self.robot.gripper_close(force)

    def gripper_width(self) -> float:
        return self.robot.gripper_width()


class ImageNoiseCamera:
    """A Camera whose colour images carry Gaussian sensor noise (depth noise is the camera's own)."""

    def __init__(self, camera, sigma: float, seed: int) -> None:
        self.camera = camera
        self.sigma = sigma
        self.rng = np.random.default_rng(seed)

    def read(self) -> RGBDFrame:
        frame = self.camera.read()
        if self.sigma > 0:
            noisy = frame.rgb.astype(np.float32) + self.rng.normal(0.0, self.sigma, frame.rgb.shape)
            frame = dataclasses.replace(frame, rgb=np.clip(np.rint(noisy), 0, 255).astype(np.uint8))
        return frame


class WorldClock:
    """The twin's time: sleeping steps the physics (the arm keeps holding its last targets)."""

    def __init__(self, world) -> None:
        self.world = world

    def now(self) -> float:
        return float(self.world.data.time)

    def sleep(self, seconds: float) -> None:
        self.world.step(max(1, int(round(seconds / self.world.model.opt.timestep))))


@dataclass
class SimRig:
    world: object
    robot: EncoderNoiseRobot
    camera: ImageNoiseCamera
    kinematics: Kinematics
    clock: WorldClock
    config: CellConfig  # what the routine is told (the nominal camera pose)
    true_camera_pose: np.ndarray
    true_board_mount: np.ndarray
    marker: TableMarker
    true_marker_centre: np.ndarray  # centre of the marker's printed face, Base frame

    def close(self) -> None:
        self.camera.camera.close()


def _true_config(config: CellConfig, rng: np.random.Generator, errors: SimErrors) -> CellConfig:
    camera = config.camera
    position = np.add(camera.position, rng.normal(0.0, errors.camera_position_m, 3))
    rpy_deg = np.add(camera.rpy_deg, rng.normal(0.0, errors.camera_rotation_deg, 3))
    moved = dataclasses.replace(
        camera, position=tuple(map(float, position)), rpy_deg=tuple(map(float, rpy_deg))
    )
    return dataclasses.replace(config, camera=moved)


def build_sim_rig(config: CellConfig, board: BoardSpec, seed: int, errors: SimErrors = SimErrors()) -> SimRig:
    """The twin with the board on the gripper, the camera moved to a hidden pose, errors injected."""
    from twin.sim.arm import SimArm
    from twin.sim.camera import SimCamera
    from twin.sim.world import SimWorld

    rng = np.random.default_rng(seed)
    true_config = _true_config(config, rng, errors)
    mount = perturb(
        nominal_board_mount(board),
        rng.normal(0.0, errors.mount_position_m, 3),
        np.radians(rng.normal(0.0, errors.mount_rotation_deg, 3)),
    )
    marker = TableMarker()
    ws = config.workspace
    placement = np.random.default_rng([seed, 7])  # its own stream: the truth above stays as it was
    marker_on_table = np.array(
        [
            placement.uniform(ws.x_min + 0.05, ws.x_max - 0.05),
            placement.uniform(ws.y_min + 0.05, ws.y_max - 0.05),
            ws.table_z,
        ]
    )

    def extra_spec(spec: mujoco.MjSpec) -> None:
        add_board_body(spec, board, mount)
        add_table_marker(spec, marker_on_table, marker)

    world = SimWorld(true_config, seed=seed, extra_spec=extra_spec)
    robot = EncoderNoiseRobot(
        SimArm(world),
        errors.encoder_noise_deg,
        errors.encoder_resolution_deg,
        seed + 1,
        rng.normal(0.0, errors.joint_zero_deg, 6),
    )
    sim_camera = SimCamera(world, noise=errors.depth_noise, seed=seed + 2)
    camera = ImageNoiseCamera(sim_camera, errors.image_noise, seed + 3)
    kinematics = Kinematics(config.robot.tcp_offset + errors.tool_offset_m)
    return SimRig(
        world,
        robot,
        camera,
        kinematics,
        WorldClock(world),
        config,
        world.camera_pose.copy(),
        mount,
        marker,
        marker_on_table + [0.0, 0.0, MARKER_SHEET],
    )
