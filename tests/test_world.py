"""The simulated cell's world: geometry from the config, scenes that settle inside the workspace,
determinism, the spec hook, dynamic nudges and the object bookkeeping (workspace / bin / lost)."""

import colorsys

import mujoco
import numpy as np
import pytest

from twin.config import load_cell_config
from twin.description import jaw_gap
from twin.sim.objects import SHAPES, SIZE_RANGES, distinct_colors, random_object
from twin.sim.render import RGBDRenderer
from twin.sim.world import SimWorld, yaw_quat


@pytest.fixture(scope="module")
def config():
    return load_cell_config()


@pytest.fixture(scope="module")
def world(config):
    return SimWorld(config, seed=0)


def _ray_down(world, x, y):
    geom = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(world.model, world.data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]),
                         None, 1, -1, geom)
    return 1.0 - dist, world.model.geom(int(geom[0])).name


def test_cell_geometry_follows_the_config(world, config):
    world.reset("random-1", seed=0)
    ws = config.workspace
    # Table top under a workspace corner where no object lies (the object is 3+ cm inside).
    z, name = _ray_down(world, ws.x_min + 0.002, ws.y_min + 0.002)
    assert name == "table" and z == pytest.approx(ws.table_z, abs=1e-6)
    # The robot's mounting face is on the table top, in the Base frame.
    assert world.data.xpos[world.model.body("base_link").id] == pytest.approx([0, 0, ws.table_z])
    assert world.data.site_xpos[world.model.site("base").id] == pytest.approx([0, 0, 0], abs=1e-9)
    # Bin floor at its configured centre; its walls reach the configured height.
    z_bin, name = _ray_down(world, *config.bin.center)
    assert name == "bin/floor" and z_bin == pytest.approx(ws.table_z + 0.005, abs=1e-6)
    bx, by = config.bin.center
    z_wall, name = _ray_down(world, bx + config.bin.size[0] / 2 - 0.001, by)
    assert name.startswith("bin/wall")
    assert z_wall == pytest.approx(ws.table_z + config.bin.wall_height, abs=1e-6)
    # The camera is where the config says, in the OpenCV optical convention.
    assert world.camera_pose == pytest.approx(config.camera.pose, abs=1e-9)
    assert world.model.opt.timestep == 0.002


def test_reset_parks_the_arm_with_open_jaws(world, config):
    world.reset("static-easy", seed=1)
    park = np.radians(config.robot.park_deg)
    assert world.data.qpos[world.arm_qpos_adr] == pytest.approx(park, abs=1e-4)
    assert world.data.ctrl[world.arm_actuator_ids] == pytest.approx(park)
    assert world.data.qpos[world.jaw_qpos_adr] == pytest.approx([0.016, 0.016], abs=1e-4)


def test_parked_arm_is_outside_the_camera_view(world, config):
    world.reset("static-easy", seed=2)
    with RGBDRenderer(world.model, "d415", 160, 120, backend="raycast") as renderer:
        seen = {int(g) for g in np.unique(renderer.render_segmentation(world.data)) if g >= 0}
    robot_bodies = {world.model.body(n).id for n in ("base_link", "link_1", "link_2", "link_3", "link_4",
                                                     "link_5", "link_6", "xeg32")}
    seen_bodies = {int(world.model.geom_bodyid[g]) for g in seen}
    assert not seen_bodies & robot_bodies
    assert {world.object_body_ids[n] for n in world.object_names} <= seen_bodies


@pytest.mark.parametrize("scenario", ["static-hard", "random-16"])
def test_random_objects_settle_inside_the_workspace(world, config, scenario):
    ws = config.workspace
    for seed in range(3):
        world.reset(scenario, seed=seed)
        assert len(world.object_names) == int(world.scenario.num_objects)
        assert world.objects_in_workspace() == world.object_names
        assert world.objects_at_rest()
        for name, pose in world.object_poses().items():
            top = world.objects[name].extents[2]
            # On the table (not sunk into it) and not floating far above it (at most one on another).
            assert ws.table_z < pose[2, 3] < ws.table_z + 2.5 * top + 0.01, name


def test_same_seed_same_scene_bit_for_bit(config):
    a, b = SimWorld(config), SimWorld(config)
    a.reset("dynamic-hard", seed=7)
    b.reset("dynamic-hard", seed=7)
    assert np.array_equal(a.data.qpos, b.data.qpos)
    ra, rb = np.random.default_rng(3), np.random.default_rng(3)
    assert a.perturb(ra) == b.perturb(rb)
    assert np.array_equal(a.data.qpos, b.data.qpos)
    b.reset("dynamic-hard", seed=8)
    assert not np.array_equal(a.data.qpos[:7], b.data.qpos[:7]) or a.objects != b.objects


def test_perturb_moves_objects_but_keeps_them_in_the_workspace(world):
    world.reset("dynamic-hard", seed=4)
    rng = np.random.default_rng(0)
    moved_any = False
    for _ in range(3):
        before = {n: p[:2, 3].copy() for n, p in world.object_poses().items()}
        moved = world.perturb(rng)
        after = world.object_poses()
        shifts = {n: np.linalg.norm(after[n][:2, 3] - before[n]) for n in before}
        for name in moved:
            moved_any |= shifts[name] > 0.005  # a nudge is a real displacement, not jitter
        assert world.objects_in_workspace() == world.object_names
        assert world.objects_at_rest()
    assert moved_any
    # Static scenes never move by themselves.
    world.reset("static-hard", seed=4)
    qpos = world.data.qpos.copy()
    assert world.perturb(rng) == []
    assert np.array_equal(world.data.qpos, qpos)


def test_object_bookkeeping_workspace_bin_and_lost(world, config):
    world.reset("random-3", seed=5)
    a, b, c = world.object_names
    m, d = world.model, world.data
    # Drop one object into the bin and one over the table edge, by physics after placing them.
    bx, by = config.bin.center
    for name, (x, y) in ((a, (bx, by)), (b, (config.workspace.x_min - 0.1, config.workspace.y_max))):
        adr = world.object_qpos_adr[name]
        d.qpos[adr:adr + 7] = [x, y, config.workspace.table_z + 0.1, *yaw_quat(0.0)]
    mujoco.mj_forward(m, d)
    world.settle(max_time=2.0)
    assert world.objects_in_bin() == [a]
    assert world.objects_out_of_bounds() == [b]
    assert world.objects_in_workspace() == [c]


def test_extra_spec_hook_adds_bodies_and_moves_the_camera(config):
    def hook(spec: mujoco.MjSpec) -> None:
        spec.camera("d415").pos = [0.01, 0.43, 0.22]
        marker = spec.worldbody.add_body(name="marker", pos=[0.0, 0.42, config.workspace.table_z + 0.05])
        marker.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], contype=0, conaffinity=0)

    world = SimWorld(config, extra_spec=hook)
    world.reset("random-2", seed=0)  # the hook survives resets
    assert world.model.body("marker").id > 0
    assert world.camera_pose[:3, 3] == pytest.approx([0.01, 0.43, 0.22])
    assert world.camera_pose[:3, :3] == pytest.approx(config.camera.pose[:3, :3])


@pytest.mark.parametrize("shape", SHAPES)
def test_every_shape_fits_the_open_gripper(shape):
    rng = np.random.default_rng(0)
    open_gap = jaw_gap(0.016)
    assert open_gap == pytest.approx(0.033, abs=1e-4)
    for _ in range(50):
        obj = random_object(shape, rng, (1.0, 0.0, 0.0), lying_prob=0.5)
        assert obj.grasp_width <= open_gap - 0.005
        assert obj.grasp_width >= 0.02  # not so thin that a 1 mm closed gap counts as a miss
    # The upper end of the size ranges keeps one side within the opening too.
    widest = {"cube": 0, "cuboid": 1, "cylinder": 0, "prism": 1, "arch": 1}[shape]
    assert SIZE_RANGES[shape][widest][1] <= open_gap - 0.005


def test_object_masses_are_those_of_wood(world):
    world.reset("random-8", seed=3)
    for name, body in world.object_body_ids.items():
        obj = world.objects[name]
        box_volume = float(np.prod(obj.extents))
        mass = world.model.body_mass[body]
        # 700 kg/m^3, between the prism (half its box) and a full box.
        assert 0.45 * 700 * box_volume < mass <= 700 * box_volume * 1.001, name
        assert 0.003 < mass < 0.06


def test_colours_are_distinct_and_saturated():
    for seed in range(5):
        colours = np.array(distinct_colors(16, np.random.default_rng(seed)))
        hsv = np.array([colorsys.rgb_to_hsv(*c) for c in colours])
        assert hsv[:, 1].min() >= 0.7 and hsv[:, 2].min() >= 0.75  # never grey like the table
        hues = np.sort(hsv[:, 0])
        gaps = np.diff(np.append(hues, hues[0] + 1.0))
        assert gaps.min() > 0.9 / 16  # evenly spread round the hue circle
