"""Pinocchio kinematics against HIWIN's check value, MuJoCo, the DH table; IK; poses; link points."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

from twin import description  # noqa: E402
from twin.errors import UnreachableError  # noqa: E402
from twin.kinematics import Kinematics  # noqa: E402
from twin.poses import matrix_to_xyzabc, top_down_pose, xyzabc_to_matrix  # noqa: E402

HOME_DEG = [0, 0, 0, 0, -90, 0]


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def random_joints(kin: Kinematics, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(kin.lower, kin.upper, size=(n, 6))


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return math.acos(max(-1.0, min(1.0, cos)))


def test_hiwin_home_check_value(kin):
    xyz, abc = matrix_to_xyzabc(kin.fk(np.radians(HOME_DEG), "tool0"))
    np.testing.assert_allclose(xyz, [0, 368, 293.5], atol=1e-9)
    np.testing.assert_allclose(abc, [180, 0, 90], atol=1e-9)


def test_pinocchio_matches_mujoco_at_200_configurations(kin):
    model = mujoco.MjModel.from_xml_path(str(description.MJCF_PATH))
    data = mujoco.MjData(model)
    base = np.eye(4)
    base[2, 3] = -description.BASE_HEIGHT  # MuJoCo's origin is base_link; fk answers in Base
    for q in random_joints(kin, 200, seed=1):
        data.qpos[:6] = q
        data.qpos[6:8] = description.JAW_TRAVEL
        mujoco.mj_kinematics(model, data)
        for frame in ("flange", "tool0", "tcp"):
            site = data.site(frame)
            expected = np.eye(4)
            expected[:3, :3] = site.xmat.reshape(3, 3)
            expected[:3, 3] = site.xpos
            expected = base @ expected
            pose = kin.fk(q, frame)
            assert np.max(np.abs(pose[:3, 3] - expected[:3, 3])) < 1e-6
            assert rotation_angle(pose, expected) < 1e-6


def dh_tool_pose(q: np.ndarray) -> np.ndarray:
    """The standard DH table of cell-hardware.md (frame 0 = Base turned +90 deg about z)."""
    rows = (  # a, alpha (deg), d, theta(q) (deg)
        (0.030, -90, 0.0, lambda q: q[0]),
        (0.340, 0, 0.0, lambda q: -q[1] - 90),
        (0.040, -90, 0.0, lambda q: -q[2]),
        (0.0, 90, 0.338, lambda q: q[3]),
        (0.0, -90, 0.0, lambda q: -q[4]),
        (0.0, 0, 0.0865, lambda q: q[5]),
    )
    qd = np.degrees(q)
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    for a, alpha, d, theta in rows:
        t, al = math.radians(theta(qd)), math.radians(alpha)
        ct, st, ca, sa = math.cos(t), math.sin(t), math.cos(al), math.sin(al)
        pose = pose @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return pose


def test_fk_matches_the_dh_table_at_200_configurations(kin):
    for q in random_joints(kin, 200, seed=2):
        np.testing.assert_allclose(kin.fk(q, "tool0"), dh_tool_pose(q), atol=1e-9)


def test_frames_relate_as_described(kin):
    q = random_joints(kin, 1, seed=3)[0]
    flange, tool0, tcp = kin.fk(q, "flange"), kin.fk(q, "tool0"), kin.fk(q, "tcp")
    np.testing.assert_allclose(tool0[:3, 2], flange[:3, 1], atol=1e-12)  # approach = flange +y
    np.testing.assert_allclose(tcp[:3, 3], tool0[:3, 3] + 0.080 * tool0[:3, 2], atol=1e-12)
    np.testing.assert_allclose(kin.fk(q, "link_6"), flange, atol=1e-12)
    np.testing.assert_allclose(kin.fk(q, "base"), np.eye(4), atol=1e-12)
    longer = Kinematics(tcp_offset=0.125)
    np.testing.assert_allclose(longer.fk(q, "tcp")[:3, 3], tool0[:3, 3] + 0.125 * tool0[:3, 2], atol=1e-12)
    with pytest.raises(ValueError, match="frame 'tip'"):
        kin.fk(q, "tip")
    with pytest.raises(ValueError, match="6 finite angles"):
        kin.fk(q[:5])


def test_jacobian_matches_finite_differences(kin):
    q = random_joints(kin, 1, seed=4)[0]
    jac = kin.jacobian(q, "tcp")
    eps = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        plus, minus = kin.fk(q + dq, "tcp"), kin.fk(q - dq, "tcp")
        np.testing.assert_allclose(jac[:3, i], (plus[:3, 3] - minus[:3, 3]) / (2 * eps), atol=1e-6)
        skew = (plus[:3, :3] - minus[:3, :3]) / (2 * eps) @ kin.fk(q, "tcp")[:3, :3].T
        np.testing.assert_allclose(jac[3:, i], [skew[2, 1], skew[0, 2], skew[1, 0]], atol=1e-6)


def test_ik_round_trip_1000_random_poses(kin):
    solved = 0
    for q in random_joints(kin, 1000, seed=5):
        target = kin.fk(q, "tcp")
        try:
            solution = kin.ik(target, "tcp")
        except UnreachableError:
            continue
        assert kin.within_limits(solution), np.degrees(solution)
        reached = kin.fk(solution, "tcp")
        if (
            np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-4
            and math.degrees(rotation_angle(reached, target)) < 0.01
        ):
            solved += 1
    assert solved >= 990


def test_ik_returns_the_solution_nearest_the_current_joints(kin):
    q = np.radians([20, -30, 40, -30, -50, 10])
    flipped = q + np.radians([0, 0, 0, 180, 0, 180])  # same pose: the other wrist branch
    flipped[4] = -q[4]
    target = kin.fk(q, "tcp")
    np.testing.assert_allclose(kin.fk(flipped, "tcp"), target, atol=1e-12)
    np.testing.assert_allclose(kin.ik(target, q_current=q + 0.05), q, atol=1e-6)
    np.testing.assert_allclose(kin.ik(target, q_current=flipped - 0.05), flipped, atol=1e-6)
    # J6 turns two full circles: the equal angle nearest the current one comes back
    q6_turned = q.copy()
    q6_turned[5] -= 2 * math.pi
    np.testing.assert_allclose(kin.ik(target, q_current=q6_turned), q6_turned, atol=1e-6)


def test_ik_of_tool0_from_the_controller_pose(kin):
    target = xyzabc_to_matrix([0, 368, 293.5], [180, 0, 90])
    np.testing.assert_allclose(np.degrees(kin.ik(target, "tool0")), HOME_DEG, atol=1e-6)


def test_unreachable_poses_raise_with_the_reason(kin):
    with pytest.raises(UnreachableError, match=r"wrist centre would be 2\d\d\.\d mm beyond the arm's reach"):
        kin.ik(xyzabc_to_matrix([0, 900, 293.5], [180, 0, 90]), "tool0")
    with pytest.raises(
        UnreachableError, match=r"needs joint_3 = -5\d\.\d\d deg, \d\.\d\d deg beyond its limit -55"
    ):
        kin.ik(top_down_pose([0.0, 0.27, -0.17], 0.0), "tcp")
    with pytest.raises(ValueError, match="not a rotation"):
        kin.ik(np.diag([1.0, 1.0, 2.0, 1.0]))


@pytest.mark.parametrize("tcp_offset", [0.080, 0.105])
def test_tool_down_poses_over_the_workspace_are_reachable(tcp_offset):
    """What the cell needs: pointing down, 16 yaws, over the 30 x 30 cm workspace from just above the
    table up to the lift height (the pocket at the near edge is documented in API-robot.md)."""
    kin = Kinematics(tcp_offset)
    q = None
    for x in (-0.15, 0.0, 0.15):
        for y in (0.27, 0.42, 0.57):
            for z in (-0.372, -0.30, -0.23):
                for k in range(16):
                    phi = k * 2 * math.pi / 16
                    target = top_down_pose([x, y, z], phi)
                    q = kin.ik(target, "tcp", q_current=q)
                    np.testing.assert_allclose(kin.fk(q, "tcp"), target, atol=1e-5)
                    assert kin.within_limits(q)


def test_top_down_pose_matches_home_and_phi(kin):
    home_tcp = kin.fk(np.radians(HOME_DEG), "tcp")
    np.testing.assert_allclose(top_down_pose(home_tcp[:3, 3], 0.0), home_tcp, atol=1e-12)
    pose = top_down_pose([0, 0.4, -0.3], math.radians(30))
    np.testing.assert_allclose(pose[:3, 1], [math.cos(math.radians(30)), math.sin(math.radians(30)), 0])
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "xyz, abc",
    [([0, 368, 293.5], [180, 0, 90]), ([-120.5, 401, -10], [-170, 35, -60]), ([5, 6, 7], [10, -89.5, 100])],
)
def test_xyzabc_round_trip(xyz, abc):
    pose = xyzabc_to_matrix(xyz, abc)
    np.testing.assert_allclose(pose[:3, 3], np.array(xyz) / 1000)
    back_xyz, back_abc = matrix_to_xyzabc(pose)
    np.testing.assert_allclose(back_xyz, xyz, atol=1e-9)
    np.testing.assert_allclose(back_abc, abc, atol=1e-7)


def test_xyzabc_order_and_gimbal_lock():
    # R = Rz(C) Ry(B) Rx(A): A = 90 alone turns y onto z
    np.testing.assert_allclose(xyzabc_to_matrix([0, 0, 0], [90, 0, 0])[:3, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(xyzabc_to_matrix([0, 0, 0], [0, 0, 90])[:3, 0], [0, 1, 0], atol=1e-12)
    locked = xyzabc_to_matrix([0, 0, 0], [30, 90, 50])
    _, abc = matrix_to_xyzabc(locked)
    np.testing.assert_allclose(xyzabc_to_matrix([0, 0, 0], abc), locked, atol=1e-12)
    with pytest.raises(ValueError, match="3 \\+ 3 finite numbers"):
        xyzabc_to_matrix([0, 0], [0, 0, 0])


def _mujoco_lowest_z_per_body(model, data) -> dict[str, float]:
    lowest: dict[str, float] = {}
    for g in range(model.ngeom):
        if model.geom_group[g] != 3:
            continue
        body = model.body(model.geom_bodyid[g]).name
        if body == "base_link":
            continue
        pos, rot, size = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            z = pos[2] - abs(rot[2, 2]) * size[1] - size[0]
        else:
            z = pos[2] - np.abs(rot[2]) @ size
        lowest[body] = min(lowest.get(body, math.inf), z)
    return lowest


def test_link_points_bound_the_collision_geometry(kin):
    model = mujoco.MjModel.from_xml_path(str(description.MJCF_PATH))
    data = mujoco.MjData(model)
    names = np.array(kin.link_point_names)
    for q in random_joints(kin, 50, seed=6):
        data.qpos[:6] = q
        data.qpos[6:8] = description.JAW_TRAVEL
        mujoco.mj_kinematics(model, data)
        points = kin.link_points(q)
        assert points.shape == (len(names), 3)
        for body, z in _mujoco_lowest_z_per_body(model, data).items():
            assert points[names == body, 2].min() == pytest.approx(z - description.BASE_HEIGHT, abs=1e-9)


def test_link_points_see_the_jaw_tips_at_the_table(kin):
    q = kin.ik(top_down_pose([0.0, 0.42, -0.372], 0.3), "tcp")
    points = kin.link_points(q)
    lowest = int(np.argmin(points[:, 2]))
    assert points[lowest, 2] == pytest.approx(-0.372 - description.JAW_TIP_BEYOND_TCP, abs=1e-9)
    assert kin.link_point_names[lowest].startswith("jaw_")
    assert kin.link_points(np.radians(HOME_DEG))[:, 2].min() > -0.2  # home: the turret is the lowest
