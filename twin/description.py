"""The RA605-710-GC + XEG-32 description: one Python spec, written out as MJCF and as URDF.

Why one spec: MuJoCo (the twin) reads MJCF, Pinocchio (kinematics) and the viewers read URDF. Both
files are generated here from the same joint table, geometry and inertias, so they cannot drift;
tests/test_description.py checks that the committed robots/ra605/ files are current. Regenerate them
with `python -m twin.description`.

Numbers come from HIWIN's own descriptions (github HIWINCorporation/hiwin_ros2, humble-devel,
hiwin_description: joint table and link extents; HIWINCorporation/hiwin_ros, hiwin_xeg_32_support:
the gripper); masses, inertias, gains and the grip force are estimates
(robots/ra605/README.md lists which).

Frames: base_link is the arm's mounting face and the model origin. The HIWIN controller Base frame
(site/link `base`) is 0.375 m above it with the same orientation. `flange` is link_6's origin;
`tool0` is the flange rotated by rpy (-pi/2, -pi/2, 0) (z = approach = flange +y); `tcp` is tool0
moved `tcp_offset` along its z, the centre between the jaw tips.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import ROBOT_DIR
from twin.atomic import write_text_atomic
from twin.config import rotation_from_rpy

DEFAULT_TCP_OFFSET = 0.080
BASE_HEIGHT = 0.375  # HIWIN Base frame above the mounting face (base_link), metres
TOOL0_RPY = (-math.pi / 2, -math.pi / 2, 0.0)  # flange -> HIWIN tool frame

JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 7))
JAW_JOINTS = ("jaw_left", "jaw_right")
ARM_ACTUATORS = JOINT_NAMES
GRIPPER_ACTUATOR = "gripper"

# XEG-32 (flange frame, approach = +y). Jaw travel and gap from HIWIN's hiwin_xeg_32_support.
JAW_TRAVEL = 0.016  # per jaw, metres
JAW_CLOSED_GAP = 0.001  # gap between the jaw faces when both jaws are at 0
JAW_ROOT_Y = 0.0762  # jaw plates start here along the approach axis
JAW_TIP_BEYOND_TCP = 0.0032  # the stock plates end at 83.2 mm, 3.2 mm past the default tcp
JAW_PLATE_X = 0.0275  # plate thickness along the closing axis
JAW_PLATE_Z = 0.019  # plate width across the closing axis
GRIP_FORCE_N = 60.0  # squeeze force per jaw at force level H (estimate, see README)
JAW_SPEED = 0.080  # m/s, the XEG-32's top jaw speed: sets the jaw damping
MIN_TCP_OFFSET = 0.079  # jaw tips must stay beyond the gripper body (81.5 mm)
MAX_TCP_OFFSET = 0.300

URDF_PATH = ROBOT_DIR / "ra605.urdf"
MJCF_PATH = ROBOT_DIR / "ra605.xml"
SCENE_PATH = ROBOT_DIR / "scene.xml"


@dataclass(frozen=True)
class Capsule:
    """A capsule between two points with a radius, in its link's frame."""

    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (in its link's frame) from a min corner to a max corner."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @property
    def center(self) -> np.ndarray:
        return (np.array(self.lo) + np.array(self.hi)) / 2

    @property
    def half(self) -> np.ndarray:
        return (np.array(self.hi) - np.array(self.lo)) / 2


@dataclass(frozen=True)
class Cylinder:
    """A cylinder between two points with a radius (the fixed base and visual discs)."""

    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float


Shape = Capsule | Box | Cylinder


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str  # "hinge" | "slide"
    axis: tuple[float, float, float]
    lower: float  # rad or m
    upper: float
    max_velocity: float  # rad/s or m/s
    max_effort: float  # N m or N


@dataclass(frozen=True)
class Link:
    """A body: its joint to the parent (None = welded), its geometry and an estimated mass."""

    name: str
    parent: str | None
    origin: tuple[float, float, float]
    joint: Joint | None
    mass: float
    extents: Box  # the body's bounding box: the inertia is that of a solid box of this size
    collision: tuple[Shape, ...]
    visual: tuple[Shape, ...]  # () = drawn as its collision shapes
    material: str

    @property
    def visual_shapes(self) -> tuple[Shape, ...]:
        return self.visual or self.collision


def _deg(values: tuple[float, float]) -> tuple[float, float]:
    return math.radians(values[0]), math.radians(values[1])


def _arm_joint(
    i: int,
    axis: tuple[float, float, float],
    limits_deg: tuple[float, float],
    speed_deg_s: float,
    effort: float,
) -> Joint:
    lower, upper = _deg(limits_deg)
    return Joint(f"joint_{i}", "hinge", axis, lower, upper, math.radians(speed_deg_s), effort)


X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)

# Joint table (origins in the parent frame, rpy = 0) and link extents: cell-hardware.md.
# Efforts (actuator torque limits) and masses are estimates: total arm ~25 kg, wrist links light.
# fmt: off
ARM_LINKS: tuple[Link, ...] = (
    Link("base_link", None, (0, 0, 0), None, 6.0,
         Box((-0.105, -0.115, 0.0), (0.107, 0.107, 0.237)),
         (Cylinder((0.001, -0.004, 0.0), (0.001, -0.004, 0.237), 0.106),),
         (), "arm_white"),
    Link("link_1", "base_link", (0, 0, 0.375), _arm_joint(1, Z, (-165, 165), 360, 500.0), 5.5,
         Box((-0.092, -0.090, -0.145), (0.092, 0.105, 0.067)),
         (Capsule((0, 0.005, -0.060), (0, 0.005, -0.020), 0.085),
          Capsule((-0.025, 0.030, 0.0), (0.025, 0.030, 0.0), 0.067)),
         (), "arm_white"),
    Link("link_2", "link_1", (0, 0.030, 0), _arm_joint(2, X, (-125, 85), 288, 500.0), 6.0,
         Box((-0.120, -0.074, -0.070), (0.100, 0.070, 0.399)),
         (Capsule((-0.010, 0, 0.0), (-0.010, 0, 0.340), 0.070),
          Capsule((-0.050, 0, 0.0), (0.030, 0, 0.0), 0.070),
          Capsule((-0.050, 0, 0.340), (0.030, 0, 0.340), 0.059)),
         (), "arm_white"),
    Link("link_3", "link_2", (0, 0, 0.340), _arm_joint(3, X, (-55, 185), 420, 300.0), 3.0,
         Box((-0.060, -0.090, -0.050), (0.060, 0.094, 0.090)),
         (Capsule((0, -0.030, 0.020), (0, 0.034, 0.020), 0.060),),
         (), "arm_white"),
    Link("link_4", "link_3", (0, 0, 0.040), _arm_joint(4, Y, (-190, 190), 444, 100.0), 2.5,
         Box((-0.060, 0.0945, -0.0525), (0.060, 0.380, 0.0525)),
         (Capsule((0, 0.147, 0), (0, 0.300, 0), 0.0525),),
         (), "arm_white"),
    Link("link_5", "link_4", (0, 0.338, 0), _arm_joint(5, X, (-115, 115), 450, 100.0), 1.0,
         Box((-0.031, -0.040, -0.040), (0.031, 0.0725, 0.040)),
         (Capsule((0, 0.0, 0), (0, 0.0325, 0), 0.040),),
         (), "arm_grey"),
    Link("link_6", "link_5", (0, 0.0865, 0), _arm_joint(6, Y, (-360, 360), 720, 60.0), 0.3,
         Box((-0.033, -0.016, -0.033), (0.033, 0.0, 0.033)),
         (Box((-0.033, -0.016, -0.033), (0.033, 0.0, 0.033)),),
         (Cylinder((0, -0.016, 0), (0, 0.0, 0), 0.033),), "flange_dark"),
)
# fmt: on


def gripper_links(tcp_offset: float) -> tuple[Link, ...]:
    """The XEG-32 on the flange (identity mount). Jaw plates reach 3.2 mm past the tcp, as the
    stock plates do at the default 80 mm; a longer tcp_offset models user-made fingertips."""
    tip = tcp_offset + JAW_TIP_BEYOND_TCP
    jaw = Box((0.0, JAW_ROOT_Y, -JAW_PLATE_Z / 2), (JAW_PLATE_X, tip, JAW_PLATE_Z / 2))
    jaw_effort = 2 * GRIP_FORCE_N
    half_gap = JAW_CLOSED_GAP / 2
    body = Box((-0.06275, 0.016, -0.0165), (0.0729, 0.0815, 0.0165))
    adapter = Box((-0.0315, 0.0, -0.0315), (0.0315, 0.016, 0.0315))

    def jaw_link(name: str, sign: float) -> Link:
        mirrored = Box(
            (min(sign * jaw.lo[0], sign * jaw.hi[0]), jaw.lo[1], jaw.lo[2]),
            (max(sign * jaw.lo[0], sign * jaw.hi[0]), jaw.hi[1], jaw.hi[2]),
        )
        joint = Joint(name, "slide", (sign, 0.0, 0.0), 0.0, JAW_TRAVEL, JAW_SPEED, jaw_effort)
        origin = (sign * half_gap, 0.0, 0.0)
        return Link(f"{name}_link", "xeg32", origin, joint, 0.03, mirrored, (mirrored,), (), "jaw_metal")

    return (
        Link(
            "xeg32",
            "link_6",
            (0, 0, 0),
            None,
            0.8,
            Box(adapter.lo, body.hi),
            (adapter, body),
            (Cylinder((0, 0, 0), (0, 0.016, 0), 0.0315), body),
            "gripper_black",
        ),  # fmt: skip
        jaw_link("jaw_left", 1.0),
        jaw_link("jaw_right", -1.0),
    )


def robot_links(tcp_offset: float = DEFAULT_TCP_OFFSET) -> tuple[Link, ...]:
    """Every body of the arm and gripper, parents before children."""
    check_tcp_offset(tcp_offset)
    return ARM_LINKS + gripper_links(tcp_offset)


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


def tool0_rotation() -> np.ndarray:
    return rotation_from_rpy(np.array(TOOL0_RPY))


def box_inertia(mass: float, box: Box) -> np.ndarray:
    """Principal moments of a solid box: a plausible stand-in, since HIWIN publishes no inertias."""
    sx, sy, sz = 2 * box.half
    return mass / 12.0 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])


# ----------------------------------------------------------------------------------------------
# Writers. Numbers are written as the shortest text that reads back as the same float.


def _f(value: float) -> str:
    text = repr(float(value))
    text = text[:-2] if text.endswith(".0") else text
    return "0" if text == "-0" else text


def _v(values) -> str:
    return " ".join(_f(v) for v in values)


def _quat_from_matrix(rot: np.ndarray) -> np.ndarray:
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rot, dtype=float).ravel())
    return quat


# Position servos: kp (N m/rad), kv (N m s/rad, about critical for the joint's inertia), armature
# (kg m^2, the gearboxes' reflected rotor inertia). Estimates. The servo damps inside the actuator, so
# at a steady joint speed v it lags by kv/kp * v without saturating; feed ctrl = q_ref + kv/kp * v_ref
# (servo_lead) for lag-free tracking. Stable at timestep 0.002 with Euler and implicitfast alike.
ACTUATOR_GAINS = {
    "joint_1": (20000.0, 500.0, 1.0),
    "joint_2": (20000.0, 500.0, 1.0),
    "joint_3": (15000.0, 300.0, 0.6),
    "joint_4": (3000.0, 50.0, 0.15),
    "joint_5": (3000.0, 50.0, 0.15),
    "joint_6": (1000.0, 15.0, 0.04),
}
ARM_KP = np.array([ACTUATOR_GAINS[name][0] for name in JOINT_NAMES])
ARM_KV = np.array([ACTUATOR_GAINS[name][1] for name in JOINT_NAMES])
JOINT_DAMPING_FRACTION = 0.05  # passive joint friction, as a fraction of kv


def servo_lead(q_ref: np.ndarray, qdot_ref: np.ndarray) -> np.ndarray:
    """Position-servo targets that cancel the velocity lag of the arm actuators: q + kv/kp * qdot."""
    return np.asarray(q_ref) + ARM_KV / ARM_KP * np.asarray(qdot_ref)


GRIPPER_KP = 20000.0  # N/m on the mean jaw opening: saturates at the force limit beyond ~6 mm error
MATERIALS = {
    "arm_white": (0.92, 0.92, 0.9, 1),
    "arm_grey": (0.55, 0.57, 0.6, 1),
    "flange_dark": (0.25, 0.25, 0.27, 1),
    "gripper_black": (0.12, 0.12, 0.13, 1),
    "jaw_metal": (0.7, 0.72, 0.75, 1),
}


def _mjcf_geom(
    parent: ET.Element, shape: Shape, cls: str, material: str | None = None, name: str | None = None
) -> None:
    attrs = {"class": cls}
    if name:
        attrs["name"] = name
    if isinstance(shape, Box):
        attrs.update(type="box", pos=_v(shape.center), size=_v(shape.half))
    else:
        attrs.update(
            type="capsule" if isinstance(shape, Capsule) else "cylinder",
            fromto=_v(shape.p0 + shape.p1),
            size=_f(shape.radius),
        )
    if material:
        attrs["material"] = material
    ET.SubElement(parent, "geom", attrs)


def mjcf_xml(tcp_offset: float = DEFAULT_TCP_OFFSET) -> str:
    """The arm + gripper as MJCF text (Menagerie style: default classes, position actuators)."""
    links = robot_links(tcp_offset)
    root = ET.Element("mujoco", model="ra605_710_gc_xeg32")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    defaults = ET.SubElement(ET.SubElement(root, "default"), "default", {"class": "ra605"})
    ET.SubElement(defaults, "joint", axis="0 1 0")
    ET.SubElement(defaults, "site", size="0.005", group="4", rgba="1 0.3 0.1 1")
    visual = ET.SubElement(defaults, "default", {"class": "visual"})
    ET.SubElement(visual, "geom", contype="0", conaffinity="0", group="2", density="0")
    collision = ET.SubElement(defaults, "default", {"class": "collision"})
    ET.SubElement(collision, "geom", group="3", density="0", rgba="0.6 0.2 0.2 0.4")
    jaw_pad = ET.SubElement(collision, "default", {"class": "jaw_pad"})
    ET.SubElement(
        jaw_pad,
        "geom",
        condim="4",
        friction="1.5 0.02 0.001",
        solref="0.004 1",
        solimp="0.95 0.99 0.001",
        priority="1",
    )

    assets = ET.SubElement(root, "asset")
    for name, rgba in MATERIALS.items():
        ET.SubElement(assets, "material", name=name, rgba=_v(rgba))

    world = ET.SubElement(root, "worldbody")
    bodies: dict[str, ET.Element] = {}
    for link in links:
        parent = world if link.parent is None else bodies[link.parent]
        attrs = {"name": link.name, "pos": _v(link.origin)}
        if link.parent is None:
            attrs["childclass"] = "ra605"
        else:
            attrs["gravcomp"] = "1"  # the servo drives hold the arm and gripper against gravity
        body = ET.SubElement(parent, "body", attrs)
        bodies[link.name] = body
        ET.SubElement(
            body,
            "inertial",
            pos=_v(link.extents.center),
            mass=_f(link.mass),
            diaginertia=_v(box_inertia(link.mass, link.extents)),
        )
        if link.joint is not None:
            joint = link.joint
            jattrs = {
                "name": joint.name,
                "type": joint.kind,
                "axis": _v(joint.axis),
                "range": _v((joint.lower, joint.upper)),
            }
            if joint.kind == "hinge":
                _kp, kv, armature = ACTUATOR_GAINS[joint.name]
                jattrs.update(damping=_f(JOINT_DAMPING_FRACTION * kv), armature=_f(armature))
            else:
                # Joint damping (implicit in every integrator) caps the free jaw speed at JAW_SPEED.
                jattrs.update(damping=_f(GRIP_FORCE_N / JAW_SPEED), armature="0.01")
            ET.SubElement(body, "joint", jattrs)
        for shape in link.visual_shapes:
            _mjcf_geom(body, shape, "visual", link.material)
        cls = "jaw_pad" if link.name.startswith("jaw_") else "collision"
        for k, shape in enumerate(link.collision):
            _mjcf_geom(body, shape, cls, name=f"{link.name}_collision_{k}")
        if link.name == "base_link":
            ET.SubElement(body, "site", name="base", pos=_v((0, 0, BASE_HEIGHT)))
        if link.name == "link_6":
            quat = _v(_quat_from_matrix(tool0_rotation()))
            ET.SubElement(body, "site", name="flange")
            ET.SubElement(body, "site", name="tool0", quat=quat)
            ET.SubElement(body, "site", name="tcp", pos=_v((0, tcp_offset, 0)), quat=quat)

    # base_link is welded to the world, so MuJoCo's parent-child filter does not cover link_1.
    ET.SubElement(ET.SubElement(root, "contact"), "exclude", body1="base_link", body2="link_1")
    tendon = ET.SubElement(ET.SubElement(root, "tendon"), "fixed", name="jaw_opening")
    for name in JAW_JOINTS:
        ET.SubElement(tendon, "joint", joint=name, coef="0.5")
    equality = ET.SubElement(root, "equality")
    ET.SubElement(
        equality,
        "joint",
        name="jaws_together",
        joint1="jaw_left",
        joint2="jaw_right",
        polycoef="0 1 0 0 0",
        solref="0.005 1",
        solimp="0.95 0.99 0.001",
    )

    actuators = ET.SubElement(root, "actuator")
    arm_joints = {link.joint.name: link.joint for link in links if link.joint and link.joint.kind == "hinge"}
    for name in ARM_ACTUATORS:
        joint = arm_joints[name]
        kp, kv, _armature = ACTUATOR_GAINS[name]
        ET.SubElement(
            actuators,
            "position",
            {
                "class": "ra605",
                "name": name,
                "joint": name,
                "kp": _f(kp),
                "kv": _f(kv),
                "ctrlrange": _v((joint.lower, joint.upper)),
                "forcerange": _v((-joint.max_effort, joint.max_effort)),
            },
        )
    # ctrl = per-jaw opening (m); the tendon is the mean opening, so a tendon force F squeezes each
    # jaw with F/2: the force range is twice the grip force.
    ET.SubElement(
        actuators,
        "position",
        {
            "class": "ra605",
            "name": GRIPPER_ACTUATOR,
            "tendon": "jaw_opening",
            "kp": _f(GRIPPER_KP),
            "ctrlrange": _v((0, JAW_TRAVEL)),
            "forcerange": _v((-2 * GRIP_FORCE_N, 2 * GRIP_FORCE_N)),
        },
    )

    home = np.radians([0.0, 0.0, 0.0, 0.0, -90.0, 0.0])
    keyframes = ET.SubElement(root, "keyframe")
    ET.SubElement(
        keyframes,
        "key",
        name="home",
        qpos=_v(list(home) + [JAW_TRAVEL, JAW_TRAVEL]),
        ctrl=_v(list(home) + [JAW_TRAVEL]),
    )
    return _to_text(root)


def scene_xml() -> str:
    """A standalone scene around ra605.xml: floor at the mounting face, light, sky."""
    root = ET.Element("mujoco", model="ra605 scene")
    ET.SubElement(root, "include", file="ra605.xml")
    ET.SubElement(root, "statistic", center="0 0.35 0.4", extent="1.0")
    ET.SubElement(root, "option", integrator="implicitfast", timestep="0.002")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "headlight", diffuse="0.6 0.6 0.6", ambient="0.3 0.3 0.3", specular="0 0 0")
    ET.SubElement(visual, "global", azimuth="120", elevation="-20")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(
        asset,
        "texture",
        type="skybox",
        builtin="gradient",
        rgb1="0.3 0.5 0.7",
        rgb2="0 0 0",
        width="512",
        height="3072",
    )
    ET.SubElement(
        asset,
        "texture",
        type="2d",
        name="groundplane",
        builtin="checker",
        mark="edge",
        rgb1="0.2 0.3 0.4",
        rgb2="0.1 0.2 0.3",
        markrgb="0.8 0.8 0.8",
        width="300",
        height="300",
    )
    ET.SubElement(
        asset,
        "material",
        name="groundplane",
        texture="groundplane",
        texuniform="true",
        texrepeat="5 5",
        reflectance="0.2",
    )
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0 0 1.5", dir="0 0 -1", directional="true")
    ET.SubElement(world, "geom", name="floor", size="0 0 0.05", type="plane", material="groundplane")
    return _to_text(root)


def _urdf_origin(parent: ET.Element, xyz, rpy=(0.0, 0.0, 0.0)) -> None:
    ET.SubElement(parent, "origin", xyz=_v(xyz), rpy=_v(rpy))


def _rpy_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """rpy turning +z onto a unit direction (URDF cylinders lie along their origin's z)."""
    d = direction / np.linalg.norm(direction)
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])
    yaw = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-12 else 0.0
    return 0.0, pitch, yaw


def _urdf_shapes(link_el: ET.Element, tag: str, shape: Shape, material: str | None) -> None:
    """One shape as URDF elements; a capsule becomes a cylinder and two spheres (URDF has no capsule)."""

    def element(xyz, rpy, geometry: str, **attrs: str) -> None:
        el = ET.SubElement(link_el, tag)
        _urdf_origin(el, xyz, rpy)
        ET.SubElement(ET.SubElement(el, "geometry"), geometry, attrs)
        if material:
            ET.SubElement(el, "material", name=material)

    if isinstance(shape, Box):
        element(shape.center, (0, 0, 0), "box", size=_v(2 * shape.half))
        return
    p0, p1 = np.array(shape.p0, float), np.array(shape.p1, float)
    axis = p1 - p0
    element(
        (p0 + p1) / 2, _rpy_z_to(axis), "cylinder", radius=_f(shape.radius), length=_f(np.linalg.norm(axis))
    )
    if isinstance(shape, Capsule):
        for end in (p0, p1):
            element(end, (0, 0, 0), "sphere", radius=_f(shape.radius))


def urdf_xml(tcp_offset: float = DEFAULT_TCP_OFFSET) -> str:
    """The arm + gripper as URDF text (jaw_right mimics jaw_left); frames base/flange/tool0/tcp as
    fixed links."""
    links = robot_links(tcp_offset)
    root = ET.Element("robot", name="ra605_710_gc_xeg32")
    for name, rgba in MATERIALS.items():
        ET.SubElement(ET.SubElement(root, "material", name=name), "color", rgba=_v(rgba))

    def fixed_frame(name: str, parent: str, xyz, rpy=(0.0, 0.0, 0.0)) -> None:
        ET.SubElement(root, "link", name=name)
        joint = ET.SubElement(root, "joint", name=f"{parent}-{name}", type="fixed")
        _urdf_origin(joint, xyz, rpy)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=name)

    for link in links:
        link_el = ET.SubElement(root, "link", name=link.name)
        inertial = ET.SubElement(link_el, "inertial")
        _urdf_origin(inertial, link.extents.center)
        ET.SubElement(inertial, "mass", value=_f(link.mass))
        ixx, iyy, izz = box_inertia(link.mass, link.extents)
        ET.SubElement(inertial, "inertia", ixx=_f(ixx), ixy="0", ixz="0", iyy=_f(iyy), iyz="0", izz=_f(izz))
        for shape in link.visual_shapes:
            _urdf_shapes(link_el, "visual", shape, link.material)
        for shape in link.collision:
            _urdf_shapes(link_el, "collision", shape, None)
        if link.parent is None:
            fixed_frame("base", link.name, (0, 0, BASE_HEIGHT))
            continue
        joint = link.joint
        if joint is None:
            joint_el = ET.SubElement(root, "joint", name=f"{link.parent}-{link.name}", type="fixed")
        else:
            kind = "revolute" if joint.kind == "hinge" else "prismatic"
            joint_el = ET.SubElement(root, "joint", name=joint.name, type=kind)
        _urdf_origin(joint_el, link.origin)
        ET.SubElement(joint_el, "parent", link=link.parent)
        ET.SubElement(joint_el, "child", link=link.name)
        if joint is not None:
            ET.SubElement(joint_el, "axis", xyz=_v(joint.axis))
            ET.SubElement(
                joint_el,
                "limit",
                lower=_f(joint.lower),
                upper=_f(joint.upper),
                effort=_f(joint.max_effort),
                velocity=_f(joint.max_velocity),
            )
            if joint.name == "jaw_right":
                ET.SubElement(joint_el, "mimic", joint="jaw_left", multiplier="1", offset="0")
        if link.name == "link_6":
            fixed_frame("flange", "link_6", (0, 0, 0))
            fixed_frame("tool0", "flange", (0, 0, 0), TOOL0_RPY)
            fixed_frame("tcp", "tool0", (0, 0, tcp_offset))
    return _to_text(root)


def _to_text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    header = "<!-- Generated by twin/description.py (python -m twin.description): do not edit. -->\n"
    return header + ET.tostring(root, encoding="unicode") + "\n"


def robot_spec(tcp_offset: float = DEFAULT_TCP_OFFSET):
    """The arm + gripper as a mujoco.MjSpec, ready to attach into a world (base_link at its origin)."""
    import mujoco

    return mujoco.MjSpec.from_string(mjcf_xml(tcp_offset))


def generated_files() -> dict[Path, str]:
    """Every committed description file and the text it must hold."""
    return {MJCF_PATH: mjcf_xml(), URDF_PATH: urdf_xml(), SCENE_PATH: scene_xml()}


def write_files() -> list[Path]:
    """(Re)write the committed description files atomically; returns the paths that changed."""
    changed = []
    for path, text in generated_files().items():
        if path.exists() and path.read_text() == text:
            continue
        write_text_atomic(path, text)
        changed.append(path)
    return changed


if __name__ == "__main__":
    for changed_path in write_files():
        print(f"wrote {changed_path}", file=sys.stderr)
