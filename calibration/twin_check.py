"""Vetting calibration poses in the MuJoCo twin before the arm moves: is the board really visible
(no link between the camera and any corner) and is the arm free of collisions?

The twin is built from the configured cell (nominal camera pose) with the board at its nominal
mount, so the same check runs before real-cell calibrations.
"""

from __future__ import annotations

import mujoco
import numpy as np

from calibration.board import BoardSpec
from calibration.pose_plan import board_outline
from calibration.sim_rig import BOARD_BODY, add_board_body
from twin.config import CellConfig

VISIBLE_GROUPS = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)  # what a camera render shows
CORNER_CLEARANCE = 0.002  # a hit this much nearer than a corner counts as hiding it
PENETRATION = 1e-4  # contacts deeper than this are collisions


class TwinCheck:
    def __init__(self, config: CellConfig, board: BoardSpec, board_mount: np.ndarray) -> None:
        from twin.sim.world import SimWorld, subtree_bodies

        self.board = board
        self.world = SimWorld(config, extra_spec=lambda spec: add_board_body(spec, board, board_mount))
        self.model = self.world.model
        self.data = mujoco.MjData(self.model)
        self.board_body = self.model.body(BOARD_BODY).id
        self.camera_pose = config.camera.pose
        self.points = np.vstack([board.corner_points(), board_outline(board)])
        self.robot_bodies = subtree_bodies(self.model, "base_link")

    def _pose(self, q: np.ndarray) -> None:
        self.data.qpos[:] = self.model.qpos0
        self.data.qpos[self.world.arm_qpos_adr] = q
        mujoco.mj_forward(self.model, self.data)

    def board_visible(self, q: np.ndarray, base_from_board: np.ndarray) -> bool:
        """True when a ray from the camera reaches every board corner without hitting anything else."""
        self._pose(q)
        origin = self.camera_pose[:3, 3].astype(float)
        targets = self.points @ base_from_board[:3, :3].T + base_from_board[:3, 3]
        vectors = targets - origin
        distances = np.linalg.norm(vectors, axis=1)
        directions = vectors / distances[:, None]
        geom = np.zeros(len(targets), dtype=np.int32)
        hit = np.zeros(len(targets))
        mujoco.mj_multiRay(
            self.model,
            self.data,
            origin,
            directions.ravel(),
            VISIBLE_GROUPS,
            1,
            self.board_body,
            geom,
            hit,
            None,
            len(targets),
            10.0,
        )
        blocked = (hit >= 0) & (hit < distances - CORNER_CLEARANCE)
        return not bool(blocked.any())

    def collisions(self, q: np.ndarray) -> list[str]:
        """Names of geom pairs in contact (penetrating) that involve the arm, at configuration q."""
        self._pose(q)
        found = []
        for contact in self.data.contact[: self.data.ncon]:
            bodies = {int(self.model.geom_bodyid[contact.geom1]), int(self.model.geom_bodyid[contact.geom2])}
            if contact.dist < -PENETRATION and bodies & self.robot_bodies:
                found.append(f"{self.model.geom(contact.geom1).name}/{self.model.geom(contact.geom2).name}")
        return found
