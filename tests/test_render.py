"""RGB-D rendering: the GL and ray-cast backends agree, depth is along the optical axis, the image
obeys the configured intrinsics, the camera sees the whole workspace, and SimCamera's frames."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.interfaces import Camera
from twin.perception import make_heightmaps
from twin.sim.camera import SimCamera
from twin.sim.render import RGBDRenderer, gl_available
from twin.sim.world import TABLE_RGBA, SimWorld
from twin.types import RGBDFrame

needs_gl = pytest.mark.skipif(not gl_available(), reason="no offscreen OpenGL (MUJOCO_GL=egl/osmesa)")


@pytest.fixture(scope="module")
def config():
    return load_cell_config()


@pytest.fixture(scope="module")
def world(config):
    world = SimWorld(config)
    world.reset("static-hard", seed=11)
    return world


@pytest.fixture(scope="module")
def raycast_image(world, config):
    with RGBDRenderer(world.model, "d415", config.camera.width, config.camera.height, "raycast") as r:
        return r.render(world.data)


@needs_gl
def test_gl_and_raycast_agree(world, config, raycast_image):
    with RGBDRenderer(world.model, "d415", config.camera.width, config.camera.height, "gl") as gl:
        assert gl.backend == "gl"
        rgb_gl, depth_gl = gl.render(world.data)
    rgb_rc, depth_rc = raycast_image
    assert depth_gl.dtype == depth_rc.dtype == np.float32 and rgb_gl.dtype == rgb_rc.dtype == np.uint8
    assert depth_gl.shape == depth_rc.shape == (480, 640) and rgb_gl.shape == rgb_rc.shape == (480, 640, 3)
    diff = np.abs(depth_gl.astype(float) - depth_rc)
    assert np.percentile(diff, 99) < 2e-4  # 0.2 mm: the same surfaces at the same pixels
    assert np.mean(diff > 2e-3) < 0.002  # only a few silhouette pixels may differ by more
    # Colours: the ray caster shades with the same lights (Lambert, no highlights): close to GL.
    assert np.abs(rgb_gl.astype(float) - rgb_rc).mean() < 8.0
    objects = depth_rc < depth_rc.max() - 0.003
    agree = np.argmax(rgb_gl[objects], axis=1) == np.argmax(rgb_rc[objects], axis=1)
    assert agree.mean() > 0.95
    # And the heightmaps the policy sees are the same from either backend.
    ws, k = config.workspace, config.camera.intrinsics
    maps = [make_heightmaps(RGBDFrame(rgb, depth, k, 0.0), world.camera_pose, ws.bounds, ws.heightmap_size)
            for rgb, depth in ((rgb_gl, depth_gl), (rgb_rc, depth_rc))]
    height_diff = np.abs(maps[0].depth - maps[1].depth)
    assert np.percentile(height_diff, 99.5) < 1e-3 and maps[0].depth.max() > 0.02


def test_depth_is_along_the_optical_axis(config, raycast_image):
    # Looking straight down on a flat table: every table pixel is at the same depth, although the
    # rays to the image corners are 20 % longer than the central one.
    _, depth = raycast_image
    table_depth = config.camera.position[2] - config.workspace.table_z
    for row, col in ((2, 2), (2, 637), (477, 2), (477, 637), (240, 10)):
        assert depth[row, col] == pytest.approx(table_depth, abs=1e-5)


def test_image_obeys_the_configured_intrinsics(world, config, raycast_image):
    # Project each object's top centre with the config's pinhole model: that pixel shows the object.
    rgb, depth = raycast_image
    k = config.camera.intrinsics
    base_to_cam = np.linalg.inv(world.camera_pose)
    checked = 0
    for name, pose in world.object_poses().items():
        obj = world.objects[name]
        if obj.shape == "arch" or (obj.shape == "prism"):
            continue  # their top centre is a gap or a ridge
        top = pose[:3, 3] + pose[:3, 2] * obj.extents[2] / 2
        if pose[2, 2] < 0.99:
            continue  # tilted (resting on another object)
        p = base_to_cam @ np.append(top, 1.0)
        u, v = k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy
        col, row = int(round(u)), int(round(v))
        assert depth[row, col] == pytest.approx(p[2], abs=1e-4), name
        # A level top face under the lights straight above: albedo x (ambient + both diffuse terms).
        light = 0.35 + 0.4 + 0.6
        expected = np.clip(np.array(obj.color) * light * 255, 0, 255)
        assert np.abs(rgb[row, col].astype(float) - expected).max() <= 3.0, name
        checked += 1
    assert checked >= 3


def test_camera_sees_the_whole_workspace_with_margin(world, config, raycast_image):
    ws = config.workspace
    k = config.camera.intrinsics
    base_to_cam = np.linalg.inv(world.camera_pose)
    margin = 0.03
    # Corners of the workspace grown by 3 cm, on the table and 5 cm above it, project inside the image.
    for x in (ws.x_min - margin, ws.x_max + margin):
        for y in (ws.y_min - margin, ws.y_max + margin):
            for z in (ws.table_z, ws.table_z + 0.05):
                p = base_to_cam @ np.array([x, y, z, 1.0])
                u, v = k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy
                assert 0 <= u < k.width and 0 <= v < k.height, (x, y, z, u, v)
    # And in an empty cell every heightmap cell of the workspace sees the table (no hole, no arm).
    empty = SimWorld(config)
    with RGBDRenderer(empty.model, "d415", k.width, k.height, "raycast") as renderer:
        rgb, depth = renderer.render(empty.data)
    maps = make_heightmaps(RGBDFrame(rgb, depth, k, 0.0), empty.camera_pose, ws.bounds, ws.heightmap_size)
    # The table, lit from straight above: albedo x (ambient + headlight + ceiling light).
    table = np.clip(np.array(TABLE_RGBA[:3]) * (0.35 + 0.4 + 0.6), 0, 1) * 255
    assert np.all(np.abs(maps.color.astype(float) - table).max(axis=2) <= 1.0)
    assert np.abs(maps.depth).max() < 1e-4


def test_auto_falls_back_to_raycast_without_gl(tmp_path):
    # A fresh interpreter where MuJoCo has no GL backend at all.
    script = (
        "import json\n"
        "from twin.config import load_cell_config\n"
        "from twin.sim.world import SimWorld\n"
        "from twin.sim.camera import SimCamera\n"
        "w = SimWorld(load_cell_config()); w.reset('random-2', seed=0)\n"
        "cam = SimCamera(w, noise=False)\n"
        "f = cam.read()\n"
        "print(json.dumps({'backend': cam.render_backend, 'depth': float(f.depth[240, 320])}))\n"
    )
    env = {**os.environ, "MUJOCO_GL": "disable"}
    result = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                            timeout=120, check=True)
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["backend"] == "raycast"
    assert 0.5 < report["depth"] < 0.61


def test_forced_backend_and_bad_backend(world):
    with RGBDRenderer(world.model, "d415", 64, 48, backend="raycast") as r:
        assert r.backend == "raycast"
    with pytest.raises(ValueError, match="backend 'vulkan'"):
        RGBDRenderer(world.model, "d415", 64, 48, backend="vulkan")


def test_sim_camera_frames(config):
    world = SimWorld(config)
    world.reset("static-easy", seed=2)
    clean = SimCamera(world, noise=False, backend="raycast")
    assert isinstance(clean, Camera)
    world.step(50)
    frame = clean.read()
    assert frame.intrinsics == config.camera.intrinsics
    assert frame.timestamp == pytest.approx(world.time) and frame.timestamp > 0
    assert frame.depth.dtype == np.float32 and frame.rgb.shape == (480, 640, 3)
    valid = frame.depth[frame.depth > 0]
    assert valid.min() >= config.camera.depth_min and valid.max() <= config.camera.depth_max
    # Noise on: depth differs from the clean one at the D415's scale, and the same seed repeats it.
    noisy_a = SimCamera(world, noise=True, seed=5, backend="raycast").read().depth
    noisy_b = SimCamera(world, noise=True, seed=5, backend="raycast").read().depth
    assert np.array_equal(noisy_a, noisy_b)
    both = (noisy_a > 0) & (frame.depth > 0)
    rms = np.sqrt(np.mean((noisy_a[both] - frame.depth[both]) ** 2))
    assert 2e-4 < rms < 5e-3
    # After a reset (a new model) the camera renders the new scene.
    world.reset("packed-cubes-3x3", seed=0)
    assert not np.array_equal(clean.read().depth, frame.depth)
