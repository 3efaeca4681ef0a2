"""The RA605 + XEG-32 description (robots/ra605/ra605.xml): HIWIN's facts respected, the code's
constants in agreement with it, Pinocchio's model built from it, physics behaves."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import pinocchio as pin  # noqa: E402

from twin import description  # noqa: E402

# The joint table of cell-hardware.md, typed in independently of the MJCF.
FACTS = {
    "joint_1": ((0, 0, 0.375), (0, 0, 1), (-165, 165)),
    "joint_2": ((0, 0.030, 0), (1, 0, 0), (-125, 85)),
    "joint_3": ((0, 0, 0.340), (1, 0, 0), (-55, 185)),
    "joint_4": ((0, 0, 0.040), (0, 1, 0), (-190, 190)),
    "joint_5": ((0, 0.338, 0), (1, 0, 0), (-115, 115)),
    "joint_6": ((0, 0.0865, 0), (0, 1, 0), (-360, 360)),
}
GRIP_FORCE_N = 60.0  # per jaw at force level H (robots/ra605/README.md: an estimate)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(description.SCENE_PATH))


def test_the_code_constants_agree_with_the_mjcf(model):
    assert tuple(model.joint(i).name for i in range(model.njnt)) == (*description.JOINT_NAMES,
                                                                       *description.JAW_JOINTS)
    assert tuple(model.actuator(i).name for i in range(model.nu)) == (*description.ARM_ACTUATORS,
                                                                       description.GRIPPER_ACTUATOR)
    np.testing.assert_allclose(model.site("base").pos, [0, 0, description.BASE_HEIGHT])
    np.testing.assert_allclose(model.body("link_1").pos, [0, 0, description.BASE_HEIGHT])
    np.testing.assert_allclose(model.site("tcp").pos, [0, description.DEFAULT_TCP_OFFSET, 0])
    left, right = model.body("jaw_left_link"), model.body("jaw_right_link")
    assert left.pos[0] - right.pos[0] == pytest.approx(description.JAW_CLOSED_GAP)
    for jaw in description.JAW_JOINTS:
        np.testing.assert_allclose(model.joint(jaw).range, [0, description.JAW_TRAVEL])
    plate = model.geom("jaw_left_link_collision_0")
    np.testing.assert_allclose(2 * plate.size[[0, 2]], [description.JAW_PLATE_X, description.JAW_PLATE_Z])
    assert plate.pos[1] + plate.size[1] == pytest.approx(
        description.DEFAULT_TCP_OFFSET + description.JAW_TIP_BEYOND_TCP)


def test_joints_and_actuators_take_their_settings_from_default_classes():
    root = ET.parse(description.MJCF_PATH).getroot()
    for element in root.find("worldbody").iter("joint"):
        assert element.get("class") and not {"damping", "armature"} & set(element.attrib), element.attrib
    for element in root.find("actuator"):
        if element.get("joint"):
            assert element.get("class") and not {"kp", "kv", "forcerange", "ctrlrange"} & set(element.attrib)


def test_mjcf_joints_match_the_hiwin_table(model):
    for name, (origin, axis, limits) in FACTS.items():
        joint = model.joint(name)
        body = model.body(model.jnt_bodyid[joint.id])
        np.testing.assert_allclose(body.pos, origin, atol=1e-12)
        np.testing.assert_allclose(body.quat, [1, 0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(joint.axis, axis, atol=1e-12)
        np.testing.assert_allclose(np.degrees(joint.range), limits, atol=1e-9)
        actuator = model.actuator(name)
        assert actuator.trnid[0] == joint.id
        assert actuator.forcerange[1] > 0 and actuator.gainprm[0] > 0


def test_pinocchio_builds_the_same_joints_from_the_mjcf():
    pinocchio = pin.buildModelFromMJCF(str(description.MJCF_PATH))
    for name, (origin, axis, limits) in FACTS.items():
        jid = pinocchio.getJointId(name)
        np.testing.assert_allclose(pinocchio.jointPlacements[jid].translation, origin, atol=1e-12)
        np.testing.assert_allclose(pinocchio.jointPlacements[jid].rotation, np.eye(3), atol=1e-12)
        idx = pinocchio.joints[jid].idx_q
        np.testing.assert_allclose(
            np.degrees([pinocchio.lowerPositionLimit[idx], pinocchio.upperPositionLimit[idx]]), limits,
            atol=1e-7
        )
        # the axis: a unit joint motion rotates about it
        motion = pinocchio.joints[jid].shortname()
        assert motion.endswith("RX" if axis[0] else "RY" if axis[1] else "RZ")


def test_sites_keyframe_and_classes(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(np.degrees(data.qpos[:6]), [0, 0, 0, 0, -90, 0], atol=1e-12)
    np.testing.assert_allclose(data.qpos[6:8], [0.016, 0.016])
    np.testing.assert_allclose(data.site("base").xpos, [0, 0, 0.375])
    tool0, tcp = data.site("tool0"), data.site("tcp")
    np.testing.assert_allclose(tool0.xpos, [0, 0.368, 0.375 + 0.2935], atol=1e-12)
    approach = tool0.xmat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(approach, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(tcp.xpos, tool0.xpos + 0.080 * approach, atol=1e-12)
    groups = {int(g) for g, ct in zip(model.geom_group, model.geom_contype, strict=True) if ct}
    assert groups == {0, 3}  # the floor (scene) and the robot's collision geoms only
    visual = model.geom_group == 2
    assert (
        visual.sum() > 10
        and not model.geom_contype[visual].any()
        and not model.geom_conaffinity[visual].any()
    )


def test_masses_are_plausible(model):
    arm = sum(model.body(f"link_{i}").mass[0] for i in range(1, 7)) + model.body("base_link").mass[0]
    assert 20.0 <= arm <= 30.0  # HIWIN publishes none; about 25 kg total
    for i in range(model.nbody):
        if i:
            assert np.all(model.body_inertia[i] > 0)


def test_tcp_offset_is_a_parameter():
    spec = description.robot_spec(0.120)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    offset = d.site("tcp").xpos - d.site("flange").xpos
    np.testing.assert_allclose(offset, 0.120 * d.site("flange").xmat.reshape(3, 3)[:, 1], atol=1e-12)
    # the jaw plates reach 3.2 mm past the tcp, as the stock plates do at 80 mm
    jaw = m.geom("jaw_left_link_collision_0")
    assert math.isclose(jaw.pos[1] + jaw.size[1], 0.1232, abs_tol=1e-12)
    with pytest.raises(ValueError, match="tcp_offset 0.01"):
        description.robot_spec(0.01)


def test_attaches_into_a_world_at_the_table():
    world = mujoco.MjSpec()
    block = world.worldbody.add_body(name="block", pos=[0, 0.4, -0.3])
    block.add_freejoint()
    block.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01] * 3)
    frame = world.worldbody.add_frame(pos=[0, 0, -0.375])
    frame.attach_body(description.robot_spec().body("base_link"), "robot/", "")
    m = world.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("robot/home").id)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.site("robot/base").xpos, 0, atol=1e-12)
    np.testing.assert_allclose(d.site("robot/tool0").xpos, [0, 0.368, 0.2935], atol=1e-12)
    assert m.nu == 7 and m.actuator("robot/gripper").id == 6


def _jaw_gap(m: mujoco.MjModel, d: mujoco.MjData) -> float:
    left, right = d.geom("jaw_left_link_collision_0"), d.geom("jaw_right_link_collision_0")
    return float(np.linalg.norm(left.xpos - right.xpos) - 2 * m.geom("jaw_left_link_collision_0").size[0])


def test_jaw_gap_open_and_closed_in_physics(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for opening, gap_mm in ((0.0, 1.0), (description.JAW_TRAVEL, 33.0), (0.008, 17.0)):
        data.ctrl[model.actuator("gripper").id] = opening
        for _ in range(600):  # 1.2 s: the jaws travel 16 mm at <= 80 mm/s
            mujoco.mj_step(model, data)
        assert _jaw_gap(model, data) * 1000 == pytest.approx(gap_mm, abs=0.05)
        assert description.jaw_gap(opening) * 1000 == pytest.approx(gap_mm)
        assert description.jaw_opening(gap_mm / 1000) == pytest.approx(opening)
    with pytest.raises(ValueError, match="jaw gap 0.05"):
        description.jaw_opening(0.05)


def test_jaws_stop_on_an_object_with_the_grip_force():
    # fingertips 120 mm from the flange, so a 20 mm cube fits between the jaws below the body
    world = description.robot_spec(0.120)
    world.option.gravity = [0, 0, 0]
    block = world.worldbody.add_body(name="block")
    block.add_freejoint()
    block.add_geom(name="block", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.010, 0.010, 0.010], mass=0.05)
    m = world.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    d.qpos[8:11] = d.site("tcp").xpos
    d.ctrl[m.actuator("gripper").id] = 0.0
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert _jaw_gap(m, d) == pytest.approx(0.020, abs=0.001)  # stopped on the 20 mm block
    squeeze, force = 0.0, np.zeros(6)
    for i in range(d.ncon):
        contact = d.contact[i]
        names = {m.geom(contact.geom1).name, m.geom(contact.geom2).name}
        if names == {"block", "jaw_left_link_collision_0"}:
            mujoco.mj_contactForce(m, d, i, force)
            squeeze += force[0]
    assert squeeze == pytest.approx(GRIP_FORCE_N, rel=0.1)


def test_arm_tracks_a_trajectory_in_physics(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    q0 = data.qpos[:6].copy()
    q1 = q0 + np.radians([90, -40, 60, 90, 60, 180])
    duration = 1.5

    def reference(t: float) -> tuple[np.ndarray, np.ndarray]:
        s = min(t / duration, 1.0)
        shape, rate = 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        return q0 + (q1 - q0) * shape, (q1 - q0) * rate * (t < duration)

    # position servos lag a steady speed v by kv/kp * v: lead the target by as much
    kp, kv = model.actuator_gainprm[:6, 0], -model.actuator_biasprm[:6, 2]
    worst = 0.0
    while data.time < 2.0:
        q_ref, qdot_ref = reference(data.time + model.opt.timestep)
        data.ctrl[:6] = q_ref + kv / kp * qdot_ref
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.max(np.abs(data.qpos[:6] - reference(data.time)[0]))))
    assert math.degrees(worst) < 0.5
    np.testing.assert_allclose(data.qpos[:6], q1, atol=math.radians(0.01))
