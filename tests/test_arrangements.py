"""Arrangement files: every shipped one loads, fits the workspace, is physically still when placed,
is really packed (no object can be grasped before a push), and malformed files give one line."""

import json
import math

import cv2
import numpy as np
import pytest

from twin.config import load_cell_config
from twin.description import JAW_PLATE_X, JAW_PLATE_Z, jaw_gap
from twin.errors import ConfigError
from twin.sim.arrangements import (
    Arrangement,
    list_arrangements,
    load_arrangement,
    save_arrangement,
)
from twin.sim.world import SimWorld

MM = 4  # footprint raster: 4 pixels per millimetre
SHIPPED = list_arrangements()


@pytest.fixture(scope="module")
def config():
    return load_cell_config()


@pytest.fixture(scope="module")
def world(config):
    return SimWorld(config)


def test_at_least_eight_packed_arrangements_ship():
    assert len(SHIPPED) >= 8


@pytest.mark.parametrize("name", SHIPPED)
def test_arrangement_loads_fits_and_stays_put(world, config, name):
    arrangement = load_arrangement(name, config.workspace.bounds)
    assert arrangement.name == name and arrangement.description
    assert all(a.object.fits_gripper() for a in arrangement.objects)
    world.reset(f"packed-{name}", seed=0)
    assert world.objects_at_rest()
    poses = world.object_poses()
    for i, item in enumerate(arrangement.objects):
        pose = poses[f"obj_{i:02d}"]
        # Resting where the file says: no overlap for the physics to resolve, nothing toppled.
        assert math.hypot(pose[0, 3] - item.x, pose[1, 3] - item.y) < 5e-4
        assert pose[2, 2] > 0.999
        assert pose[2, 3] == pytest.approx(config.workspace.table_z + item.object.extents[2] / 2, abs=1e-3)


def _footprint(item, origin, size_px):
    """The object's footprint rasterised (bool image, MM px per mm) around `origin`."""
    image = np.zeros((size_px, size_px), np.uint8)
    centre = ((item.x - origin[0]) * 1000 * MM, (item.y - origin[1]) * 1000 * MM)
    obj = item.object
    if obj.shape == "cylinder" and not obj.lying:
        cv2.circle(image, (round(centre[0]), round(centre[1])), round(obj.size[0] / 2 * 1000 * MM), 1, -1)
    else:
        ex, ey, _ = obj.extents
        box = ((centre[0], centre[1]), (ex * 1000 * MM, ey * 1000 * MM), math.degrees(item.yaw))
        cv2.fillPoly(image, [np.round(cv2.boxPoints(box)).astype(np.int32)], 1)
    return image.astype(bool)


def _jaw_plates(centre, phi, gap, origin, size_px):
    """Where the two open jaw plates stand for a grasp at `centre` closing along phi."""
    image = np.zeros((size_px, size_px), np.uint8)
    for side in (-1, 1):
        reach = gap / 2 + JAW_PLATE_X / 2
        cx = centre[0] + side * reach * math.cos(phi)
        cy = centre[1] + side * reach * math.sin(phi)
        px = ((cx - origin[0]) * 1000 * MM, (cy - origin[1]) * 1000 * MM)
        box = (px, (JAW_PLATE_X * 1000 * MM, JAW_PLATE_Z * 1000 * MM), math.degrees(phi))
        cv2.fillPoly(image, [np.round(cv2.boxPoints(box)).astype(np.int32)], 1)
    return image.astype(bool)


def _width_along(item, phi):
    obj = item.object
    if obj.shape == "cylinder" and not obj.lying:
        return obj.size[0]
    ex, ey, _ = obj.extents
    rel = phi - item.yaw
    return ex * abs(math.cos(rel)) + ey * abs(math.sin(rel))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_object_needs_a_push_before_a_grasp(config, name):
    # For every object and each of the 16 grasp rotations at its centre, either the object is wider
    # than the open jaws along that direction or a jaw plate would land on a neighbour.
    arrangement = load_arrangement(name)
    ws = config.workspace
    origin = (ws.x_min - 0.05, ws.y_min - 0.05)
    size_px = int((ws.x_max - ws.x_min + 0.1) * 1000 * MM)
    footprints = [_footprint(item, origin, size_px) for item in arrangement.objects]
    gap = jaw_gap(0.016)
    for i, item in enumerate(arrangement.objects):
        others = np.logical_or.reduce([f for j, f in enumerate(footprints) if j != i])
        for k in range(16):
            phi = k * 2 * math.pi / 16
            if _width_along(item, phi) >= gap:
                continue
            plates = _jaw_plates((item.x, item.y), phi, gap, origin, size_px)
            assert (plates & others).any(), f"{name}: object {i} ({item.object.shape}) graspable at k={k}"


def test_save_and_load_round_trip(tmp_path):
    original = load_arrangement("mixed-rows")
    path = save_arrangement(original, tmp_path / "copy.json")
    again = load_arrangement(path)
    assert again.objects == original.objects and again.description == original.description
    assert isinstance(again, Arrangement) and not list(tmp_path.glob(".*tmp"))


def _write(tmp_path, data) -> str:
    path = tmp_path / "bad.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


GOOD_OBJECT = {"shape": "cube", "size": [0.025, 0.025, 0.025], "pose": [0.0, 0.42, 0.0]}


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ("{not json", "not valid JSON"),
        ({"objects": []}, "objects = []"),
        ({"objects": [GOOD_OBJECT], "colour": 1}, "unknown key 'colour'"),
        ({"objects": [{**GOOD_OBJECT, "shape": "sphere"}]}, 'objects[0].shape = "sphere": expected one of'),
        ({"objects": [GOOD_OBJECT, {**GOOD_OBJECT, "size": [0.02, 0.02]}]}, "objects[1].size = [0.02, 0.02]"),
        ({"objects": [{**GOOD_OBJECT, "pose": [0.0, "a", 0.0]}]}, "objects[0].pose"),
        ({"objects": [{**GOOD_OBJECT, "color": [2, 0, 0]}]}, "objects[0].color"),
        ({"objects": [{**GOOD_OBJECT, "lying": True}]}, "objects[0].lying"),
        ({"objects": [{"shape": "cube", "pose": [0, 0.42, 0]}]}, "objects[0] is missing key 'size'"),
        ({"objects": [{**GOOD_OBJECT, "size": [0.02, 0.03, 0.02]}]}, "three equal sides"),
        ({"format": "other/2", "objects": [GOOD_OBJECT]}, "format = \"other/2\""),
    ],
)
def test_malformed_arrangement_is_one_line_naming_file_and_key(tmp_path, data, needle):
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as error:
        load_arrangement(path)
    message = str(error.value)
    assert "\n" not in message and message.startswith(path) and needle in message


def test_arrangement_outside_the_workspace_is_refused(tmp_path, config):
    path = _write(tmp_path, {"objects": [{**GOOD_OBJECT, "pose": [0.145, 0.42, 0.0]}]})
    with pytest.raises(ConfigError, match=r"objects\[0\]\.pose .* leaves the workspace"):
        load_arrangement(path, config.workspace.bounds)


def test_unknown_arrangement_name_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="cubes-2x2"):
        load_arrangement("no-such-scene")
