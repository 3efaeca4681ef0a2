"""The RA605-710-GC + XEG-32 description: robots/ra605/ra605.xml, and the few facts the code needs.

The MJCF file is the one source of the robot: MuJoCo (the twin) loads it through `robot_spec`, and
Pinocchio (twin.kinematics) is built from it with `pinocchio.buildModelFromMJCF`. robots/ra605/
README.md says where every number comes from (HIWIN's own descriptions: github
HIWINCorporation/hiwin_ros2, humble-devel, hiwin_description; HIWINCorporation/hiwin_ros,
hiwin_xeg_32_support) and which are estimates. The constants below are those facts the rest of the
code computes with (perception's jaw footprint, the jaw gap, the Base frame); tests/test_description.py
checks that the MJCF agrees with them.

Frames: base_link is the arm's mounting face and the model origin. The HIWIN controller Base frame
(site `base`) is 0.375 m above it with the same orientation. `flange` is link_6's origin; `tool0` is
the flange rotated by rpy (-pi/2, -pi/2, 0) (z = approach = flange +y); `tcp` is tool0 moved
`tcp_offset` along its z, the centre between the jaw tips.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from twin import ROBOT_DIR

if TYPE_CHECKING:
    import mujoco

MJCF_PATH = ROBOT_DIR / "ra605.xml"
SCENE_PATH = ROBOT_DIR / "scene.xml"

BASE_HEIGHT = 0.375  # HIWIN Base frame above the mounting face (base_link), metres
JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 7))
JAW_JOINTS = ("jaw_left", "jaw_right")
ARM_ACTUATORS = JOINT_NAMES
GRIPPER_ACTUATOR = "gripper"

# XEG-32 (flange frame, approach = +y), from HIWIN's hiwin_xeg_32_support.
DEFAULT_TCP_OFFSET = 0.080  # the stock jaw tips' centre, flange to tcp (the MJCF's tcp site)
JAW_TRAVEL = 0.016  # per jaw, metres
JAW_CLOSED_GAP = 0.001  # gap between the jaw faces when both jaws are at 0
JAW_TIP_BEYOND_TCP = 0.0032  # the stock plates end at 83.2 mm, 3.2 mm past the default tcp
JAW_PLATE_X = 0.0275  # plate thickness along the closing axis
JAW_PLATE_Z = 0.019  # plate width across the closing axis
MIN_TCP_OFFSET = 0.079  # jaw tips must stay beyond the gripper body (81.5 mm)
MAX_TCP_OFFSET = 0.300
JAW_BODIES = tuple(f"{name}_link" for name in JAW_JOINTS)


def check_tcp_offset(tcp_offset: float) -> None:
    if not (MIN_TCP_OFFSET <= tcp_offset <= MAX_TCP_OFFSET):
        raise ValueError(
            f"tcp_offset {tcp_offset!r} m: expected {MIN_TCP_OFFSET}..{MAX_TCP_OFFSET} m "
            "(flange to the centre between the jaw tips)"
        )


def jaw_gap(jaw_opening_m: float) -> float:
    """Gap between the jaw faces (m) for a per-jaw opening (0..0.016 m): 1 mm .. 33 mm."""
    if not (-1e-9 <= jaw_opening_m <= JAW_TRAVEL + 1e-9):
        raise ValueError(f"jaw opening {jaw_opening_m!r} m: expected 0..{JAW_TRAVEL} m")
    return JAW_CLOSED_GAP + 2.0 * jaw_opening_m


def jaw_opening(gap_m: float) -> float:
    """Per-jaw opening (m) for a gap between the jaw faces (1..33 mm); inverse of jaw_gap."""
    max_gap = JAW_CLOSED_GAP + 2 * JAW_TRAVEL
    if not (JAW_CLOSED_GAP - 1e-9 <= gap_m <= max_gap + 1e-9):
        raise ValueError(f"jaw gap {gap_m!r} m: expected {JAW_CLOSED_GAP}..{max_gap} m")
    return (gap_m - JAW_CLOSED_GAP) / 2.0


def robot_spec(tcp_offset: float = DEFAULT_TCP_OFFSET) -> mujoco.MjSpec:
    """The arm + gripper as a mujoco.MjSpec, ready to attach into a world (base_link at its origin),
    for a tcp `tcp_offset` from the flange: the tcp site moves there and the jaw plates reach 3.2 mm
    past it, as the stock plates do at 80 mm (a longer offset models user-made fingertips)."""
    import mujoco

    check_tcp_offset(tcp_offset)
    spec = mujoco.MjSpec.from_file(str(MJCF_PATH))
    spec.site("tcp").pos = [0.0, tcp_offset, 0.0]
    tip = tcp_offset + JAW_TIP_BEYOND_TCP
    for name in JAW_BODIES:
        body = spec.body(name)
        for geom in body.geoms:  # the plate, drawn and colliding: from its root to the new tip
            pos, size = np.array(geom.pos), np.array(geom.size)
            root = pos[1] - size[1]
            pos[1], size[1] = (root + tip) / 2, (tip - root) / 2
            geom.pos, geom.size = pos, size
        plate = body.geoms[0]
        sx, sy, sz = 2 * np.array(plate.size)
        body.ipos = [body.ipos[0], plate.pos[1], body.ipos[2]]  # a solid plate, as for every link
        body.inertia = body.mass / 12.0 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
    return spec
