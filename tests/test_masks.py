"""Masks on synthetic heightmaps: object centres (separate, touching, arch) and the push ring."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest

from twin.errors import TwinError
from twin.perception import base_to_pixel, pixel_to_base
from twin.perception.masks import (
    CLOSED_JAWS_LENGTH,
    JAW_PLATE_ACROSS,
    default_push_radii,
    grasp_mask,
    object_centres,
    object_mask,
    push_mask,
    segment_objects,
    table_level,
    workspace_is_empty,
)
from twin.sim.arrangements import list_arrangements

SIZE = 224
RES = 0.30 / SIZE


class Scene:
    """A depth + colour heightmap drawn shape by shape (each shape: its region, height, colour)."""

    def __init__(self) -> None:
        self.depth = np.zeros((SIZE, SIZE), np.float32)
        self.color = np.zeros((SIZE, SIZE, 3), np.uint8)
        self.regions: list[np.ndarray] = []

    def add(self, region: np.ndarray, height: float | np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
        self.depth[region] = height if np.isscalar(height) else height[region]
        self.color[region] = rgb
        self.regions.append(region)
        return region

    def rect(self, row: int, col: int, h: int, w: int, height: float, rgb=(200, 40, 40)) -> np.ndarray:
        region = np.zeros((SIZE, SIZE), bool)
        region[row : row + h, col : col + w] = True
        return self.add(region, height, rgb)

    def disc(self, row: int, col: int, radius: int, height: float, rgb=(40, 200, 40)) -> np.ndarray:
        img = np.zeros((SIZE, SIZE), np.uint8)
        cv2.circle(img, (col, row), radius, 1, -1)
        return self.add(img.astype(bool), height, rgb)

    def polygon(self, points: list[tuple[int, int]], height: float, rgb=(40, 40, 200)) -> np.ndarray:
        img = np.zeros((SIZE, SIZE), np.uint8)
        cv2.fillPoly(img, [np.array([(c, r) for r, c in points], np.int32)], 1)
        return self.add(img.astype(bool), height, rgb)


def centroid(region: np.ndarray) -> np.ndarray:
    return np.argwhere(region).mean(axis=0)


def match(centres: list[tuple[int, int]], regions: list[np.ndarray], tol: float) -> None:
    """Exactly one centre per region, each within `tol` pixels of that region's centroid."""
    assert len(centres) == len(regions), centres
    truth = np.array([centroid(r) for r in regions])
    for c in centres:
        errors = np.linalg.norm(truth - np.array(c), axis=1)
        assert errors.min() <= tol, (c, truth)
    found = {int(np.argmin(np.linalg.norm(truth - np.array(c), axis=1))) for c in centres}
    assert found == set(range(len(regions)))


def separated_scene() -> Scene:
    s = Scene()
    s.rect(30, 30, 22, 14, 0.025, (200, 40, 40))
    s.disc(60, 150, 12, 0.03, (40, 200, 40))
    s.polygon([(150, 40), (180, 40), (165, 70)], 0.02, (40, 40, 200))
    s.rect(160, 150, 20, 20, 0.015, (200, 200, 40))
    return s


def test_centres_of_separated_objects() -> None:
    s = separated_scene()
    match(object_centres(s.depth, s.color), s.regions, tol=1.0)
    match(object_centres(s.depth), s.regions, tol=1.0)  # no colour needed when nothing touches


def test_centres_survive_depth_noise_and_holes() -> None:
    s = separated_scene()
    rng = np.random.default_rng(3)
    noisy = s.depth + rng.normal(0, 0.00085, s.depth.shape).astype(np.float32)  # D415 at 0.6 m
    noisy[rng.random(s.depth.shape) < 0.03] = 0.0  # 3 % of cells without depth
    match(object_centres(np.maximum(noisy, 0), s.color), s.regions, tol=1.5)


def test_touching_objects_of_different_colours_get_separate_centres() -> None:
    s = Scene()
    s.rect(100, 60, 20, 20, 0.02, (200, 40, 40))
    s.rect(100, 80, 20, 20, 0.02, (40, 40, 200))  # face to face, same height: only colour differs
    s.rect(100, 100, 20, 30, 0.02, (40, 180, 40))
    match(object_centres(s.depth, s.color), s.regions, tol=1.5)
    assert len(object_centres(s.depth)) == 1  # without colour nothing tells them apart


def test_touching_objects_of_different_heights_get_separate_centres() -> None:
    s = Scene()
    s.rect(60, 60, 24, 24, 0.020, (200, 40, 40))
    s.rect(70, 84, 20, 20, 0.035, (200, 40, 40))  # same colour, 15 mm taller
    match(object_centres(s.depth, s.color), s.regions, tol=1.5)


def test_touching_round_objects_of_one_colour_and_height_split_by_shape() -> None:
    s = Scene()
    s.disc(110, 90, 12, 0.025, (120, 120, 200))
    s.disc(110, 113, 12, 0.025, (120, 120, 200))  # overlapping a pixel: one blob, two lobes
    union = s.regions[0] | s.regions[1]
    s.regions = [s.regions[0] & ~s.regions[1], s.regions[1]]
    assert cv2.connectedComponents(union.astype(np.uint8))[0] == 2  # background + one blob
    match(object_centres(s.depth, s.color), s.regions, tol=2.0)


def test_shading_and_slopes_do_not_split_one_object() -> None:
    """A lying triangular prism: two sloped faces, one lit and one in shade (same hue)."""
    s = Scene()
    rows, _ = np.indices((SIZE, SIZE))
    ridge_row, half = 112, 10
    prism = np.maximum(0.0, 0.017 * (1 - np.abs(rows - ridge_row) / half)).astype(np.float32)  # 60 deg
    region = np.zeros((SIZE, SIZE), bool)
    region[ridge_row - half + 1 : ridge_row + half, 80:140] = True
    s.add(region, prism, (200, 60, 60))
    s.color[ridge_row:, 80:140][region[ridge_row:, 80:140]] = (100, 30, 30)  # the shaded face
    centres = object_centres(s.depth, s.color)
    assert len(centres) == 1
    assert np.linalg.norm(np.array(centres[0]) - centroid(object_mask(s.depth))) <= 1.0


def arch_scene() -> tuple[Scene, np.ndarray]:
    """A C-shaped arch lying flat: its centroid falls in the gap between its legs."""
    s = Scene()
    arch = s.rect(80, 80, 8, 40, 0.02, (180, 90, 30))  # the bridge
    arch |= s.rect(88, 80, 30, 8, 0.02, (180, 90, 30))  # left leg
    arch |= s.rect(88, 112, 30, 8, 0.02, (180, 90, 30))  # right leg
    return s, arch


def test_arch_centroid_lies_in_the_gap_and_on_object_variant_moves_it_onto_the_arch() -> None:
    s, arch = arch_scene()
    (plain,) = object_centres(s.depth, s.color, method="centroid")
    assert not arch[plain]  # the paper's centre misses the object
    assert np.linalg.norm(np.array(plain) - centroid(arch)) <= 1.0
    (moved,) = object_centres(s.depth, s.color, method="on-object")
    assert arch[moved]
    dist = cv2.distanceTransform(np.pad(arch, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    assert dist[moved] >= 0.5 * dist.max()  # well inside, not on an edge
    assert 80 <= moved[0] < 88 and abs(moved[1] - plain[1]) <= 1  # on the bridge, straight above
    # a convex object keeps its centroid under both methods
    sep = separated_scene()
    assert object_centres(sep.depth, sep.color, "on-object") == object_centres(sep.depth, sep.color)


def test_grasp_mask_kinds() -> None:
    s = separated_scene()
    assert grasp_mask(s.depth, "none").all()
    binary = grasp_mask(s.depth, "binary")
    union = np.any(s.regions, axis=0)
    assert np.array_equal(binary, union)
    centre = grasp_mask(s.depth, "centre", s.color)
    assert np.count_nonzero(centre) == 4
    assert set(map(tuple, np.argwhere(centre))) == set(object_centres(s.depth, s.color))
    arch, shape = arch_scene()
    assert not np.any(grasp_mask(arch.depth, "centre", arch.color) & shape)
    assert np.count_nonzero(grasp_mask(arch.depth, "centre-on-object", arch.color) & shape) == 1
    with pytest.raises(TwinError, match="mask kind 'ring'"):
        grasp_mask(s.depth, "ring")  # type: ignore[arg-type]


def test_push_ring_excludes_object_and_far_field() -> None:
    s = separated_scene()
    objects = np.any(s.regions, axis=0)
    ring = push_mask(s.depth, "centre")
    inner, outer = default_push_radii(RES)
    assert (inner, outer) == (24, 39)
    dist = cv2.distanceTransform((~objects).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    assert not np.any(ring & objects)
    assert not np.any(ring & (dist <= inner))  # not beside the object either
    assert not np.any(ring & (dist > outer))  # nor the far field
    assert np.count_nonzero(ring) > 0.5 * np.count_nonzero((dist > inner) & (dist <= outer))
    assert push_mask(s.depth, "none").all()
    assert np.array_equal(push_mask(s.depth, "binary"), objects)
    assert not push_mask(np.zeros((SIZE, SIZE), np.float32), "centre").any()


def test_closed_jaws_never_land_on_an_object_from_the_ring() -> None:
    """At each of the 16 rotations the 56 x 19 mm closed jaws centred on any ring pixel miss every
    object pixel: the ring is where a push can start without hitting an object on the way down."""
    s = separated_scene()
    objects = np.any(s.regions, axis=0).astype(np.uint8)
    ring = push_mask(s.depth, "centre")
    half_l, half_w = CLOSED_JAWS_LENGTH / 2 / RES, JAW_PLATE_ACROSS / 2 / RES
    radius = int(np.ceil(np.hypot(half_l, half_w))) + 1
    for k in range(16):
        phi = k * 2 * np.pi / 16
        axis, across = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
        corners = [
            radius + sa * half_l * axis + sb * half_w * across
            for sa, sb in ((1, 1), (1, -1), (-1, -1), (-1, 1))
        ]
        kernel = np.zeros((2 * radius + 1, 2 * radius + 1), np.uint8)
        cv2.fillPoly(kernel, [np.round(np.array(corners)).astype(np.int32)], 1)  # (x=col, y=row)
        footprint_hits = cv2.dilate(objects, kernel).astype(bool)  # the kernel is point-symmetric
        assert not np.any(ring & footprint_hits), k
    # and the ring is tight: a much smaller margin would let the jaws land on objects
    close = push_mask(s.depth, "centre", margin_px=4)
    assert np.any(close & cv2.dilate(objects, np.ones((15, 15), np.uint8)).astype(bool))
    with pytest.raises(TwinError, match="push ring margin"):
        push_mask(s.depth, "centre", margin_px=-1)


def test_workspace_is_empty() -> None:
    rng = np.random.default_rng(5)
    noise = np.abs(rng.normal(0, 0.00085, (SIZE, SIZE))).astype(np.float32)
    assert workspace_is_empty(np.zeros((SIZE, SIZE), np.float32))
    assert workspace_is_empty(noise)  # depth noise is not an object
    speck = noise.copy()
    speck[50:55, 50:55] = 0.02  # 25 px: a stray point cluster, smaller than any object
    assert workspace_is_empty(speck)
    small = noise.copy()
    small[100:112, 100:112] = 0.015  # a 16 x 16 mm object
    assert not workspace_is_empty(small)
    assert segment_objects(small).max() == 1


@pytest.fixture(scope="module")
def sim_env():
    """The simulated cell (MuJoCo physics, rendered noisy D415) behind the environment API."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from twin.config import load_cell_config
    from twin.env import CellEnv
    from twin.kinematics import Kinematics
    from twin.sim.arm import SimArm
    from twin.sim.camera import SimCamera
    from twin.sim.world import SimWorld

    config = load_cell_config()
    world = SimWorld(config)
    camera = SimCamera(world, noise=True, seed=0)
    yield CellEnv(SimArm(world), camera, config, Kinematics(config.robot.tcp_offset), world), world
    camera.close()


@pytest.mark.parametrize("arrangement", list_arrangements())
def test_rendered_packed_scenes_get_one_centre_per_touching_object(sim_env, arrangement: str) -> None:
    """Objects that touch in every shipped packed arrangement: exactly one centre on each, within
    3 mm of the object's true position."""
    env, world = sim_env
    hm = env.reset(f"packed-{arrangement}", seed=0).heightmaps
    truth = np.array([pose[:2, 3] for pose in world.object_poses().values()])
    centres = object_centres(hm.depth, hm.color)
    found = np.array([pixel_to_base(r, c, hm)[:2] for r, c in centres])
    assert len(centres) == len(truth)
    distance = np.linalg.norm(found[:, None] - truth[None], axis=2)
    assert sorted(distance.argmin(axis=1)) == list(range(len(truth)))  # one centre per object
    assert distance.min(axis=1).max() < 0.003


@pytest.mark.parametrize("sigma", [3.0, 8.0])
def test_camera_colour_noise_and_shading_neither_split_nor_merge_objects(sigma: float) -> None:
    """A real camera's colour noise (RMS per channel) and shaded faces: still one centre per object,
    touching objects of different colours still apart."""
    rng = np.random.default_rng(int(sigma))
    s = Scene()
    s.rect(30, 30, 22, 14, 0.025, (200, 40, 40))
    s.disc(60, 150, 12, 0.03, (40, 200, 40))
    s.rect(100, 60, 20, 20, 0.02, (200, 40, 40))
    s.rect(100, 80, 20, 20, 0.02, (40, 40, 200))  # touching, same height
    s.rect(100, 100, 20, 20, 0.02, (40, 200, 40))
    color = s.color.astype(np.float32)
    color[60:75, 130:170] *= 0.6  # the disc's shaded half
    color[100:110, 60:120] *= 0.7  # and the row's
    color[s.depth == 0] = (200, 200, 190)
    color = np.clip(color + rng.normal(0, sigma, color.shape), 0, 255).astype(np.uint8)
    depth = np.maximum(s.depth + rng.normal(0, 0.00085, s.depth.shape), 0).astype(np.float32)
    match(object_centres(depth, color), s.regions, tol=1.5)


def test_dark_objects_under_colour_noise_are_never_shattered() -> None:
    """Dark colours carry little hue, so noise dominates it: such objects may merge with a touching
    neighbour but must never break into several objects."""
    rng = np.random.default_rng(2)
    s = Scene()
    s.rect(40, 40, 30, 20, 0.02, (40, 20, 20))
    s.disc(150, 150, 14, 0.025, (20, 20, 45))
    s.rect(100, 60, 20, 20, 0.02, (20, 40, 20))
    s.rect(100, 80, 20, 20, 0.02, (40, 20, 20))
    color = np.clip(s.color + rng.normal(0, 6.0, s.color.shape), 0, 255).astype(np.uint8)
    for centre in object_centres(s.depth, color):
        assert object_mask(s.depth)[centre]
    assert 3 <= len(object_centres(s.depth, color)) <= 4


@pytest.mark.parametrize(("rotation", "edge"), [(3, "inner"), (12, "outer")])
def test_a_push_from_the_ring_moves_the_object_without_landing_on_it(
    sim_env, tmp_path, rotation: int, edge: str
) -> None:
    """In the physics: a push along phi from the ring's inner or outer edge towards an isolated cube
    moves it 4-5 cm (inner) or 2-3.5 cm (outer), the closed jaws never pressing on it, and counts as
    a successful push (changed pixels): the radii of default_push_radii hold in the twin."""
    from twin.scenarios import Scenario
    from twin.types import Primitive

    env, world = sim_env
    scene = tmp_path / "cube.json"
    cube = {"shape": "cube", "size": [0.025] * 3, "pose": [0.0, 0.42, 0.0], "color": [0.8, 0.2, 0.2]}
    scene.write_text(json.dumps({"format": "twin-arrangement/1", "objects": [cube]}))
    hm = env.reset(Scenario("cube", "one cube", 1, arrangement=str(scene)), seed=0).heightmaps
    start = world.object_poses()["obj_00"][:3, 3].copy()
    phi = rotation * 2 * np.pi / 16
    ring = push_mask(hm.depth, "centre", resolution=hm.resolution)
    behind = [(start[0] - t * np.cos(phi), start[1] - t * np.sin(phi)) for t in np.arange(0.0, 0.08, 0.0005)]
    on_ring = [p for p in behind if ring[base_to_pixel(*p, hm.workspace)]]
    x, y = on_ring[0] if edge == "inner" else on_ring[-1]
    z = pixel_to_base(*base_to_pixel(x, y, hm.workspace), hm)[2]
    result = env.step(Primitive("push", (x, y, z), phi))
    moved = world.object_poses()["obj_00"][:3, 3] - start
    along = float(moved[0] * np.cos(phi) + moved[1] * np.sin(phi))
    assert result.outcome.success and not result.outcome.refused
    assert (0.04 <= along <= 0.052) if edge == "inner" else (0.02 <= along <= 0.035)
    assert abs(moved[2]) < 0.002  # never pressed down or lifted


def test_centres_from_given_labels_match_and_bad_labels_raise() -> None:
    s = separated_scene()
    labels = segment_objects(s.depth, s.color)
    assert object_centres(s.depth, labels=labels) == object_centres(s.depth, s.color)
    sparse = np.where(labels == 2, 7, np.where(labels == 3, -1, labels))  # numbers skipped, a -1
    assert object_centres(s.depth, labels=sparse) == [
        object_centres(s.depth, labels=labels)[i] for i in (0, 3, 1)
    ]
    with pytest.raises(TwinError, match="labels shape"):
        object_centres(s.depth, labels=labels[:10])


def test_a_table_above_its_configured_height_is_not_an_object() -> None:
    """A real table 8 mm higher than the config says (a mat, a calibration offset): objects are still
    exactly the objects, and a bare table is still an empty workspace."""
    rng = np.random.default_rng(9)
    s = separated_scene()
    offset = (0.008 + rng.normal(0, 0.00085, s.depth.shape)).astype(np.float32)
    raised = s.depth + offset
    assert np.array_equal(object_mask(raised), np.any(s.regions, axis=0))
    match(object_centres(raised, s.color), s.regions, tol=1.0)
    assert workspace_is_empty(offset)
    assert table_level(offset) == pytest.approx(0.008, abs=0.0005)
    assert table_level(s.depth) == 0.0
