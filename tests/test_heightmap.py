"""Heightmaps from analytically ray-cast RGB-D frames of boxes on the table (no renderer needed)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from twin.config import load_cell_config, rotation_from_rpy
from twin.errors import TwinError
from twin.perception import (
    PUSH_CHANGE_PIXELS,
    D415DepthNoise,
    base_to_pixel,
    changed_pixels,
    make_heightmaps,
    pixel_to_base,
    push_change_threshold,
    scene_changed,
)
from twin.types import CameraIntrinsics, RGBDFrame, Workspace

CELL = load_cell_config()
WS = CELL.workspace.bounds
SIZE = CELL.workspace.heightmap_size
TABLE_RGB = (90, 90, 90)


@dataclass(frozen=True)
class Box:
    """A box standing on the table: centre of its footprint (x, y), size (sx, sy, sz), yaw, colours."""

    x: float
    y: float
    size: tuple[float, float, float]
    yaw: float = 0.0
    top_rgb: tuple[int, int, int] = (220, 30, 30)
    side_rgb: tuple[int, int, int] = (30, 30, 220)


def raycast_frame(
    boxes: list[Box], pose: np.ndarray, intrinsics: CameraIntrinsics, table_z: float = WS.table_z
) -> RGBDFrame:
    """Exact depth (along the optical axis) and colour of boxes on an infinite table plane."""
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    rays_cam = np.stack(
        [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones(u.shape)], -1
    ).reshape(-1, 3)
    dirs = rays_cam @ pose[:3, :3].T  # optical z component is 1, so the ray parameter is the depth
    origin = pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_best = np.where(dirs[:, 2] < 0, (table_z - origin[2]) / dirs[:, 2], np.inf)
    rgb = np.tile(np.array(TABLE_RGB, np.uint8), (t_best.size, 1))
    for box in boxes:
        rot = rotation_from_rpy(np.array([0.0, 0.0, box.yaw]))
        centre = np.array([box.x, box.y, table_z + box.size[2] / 2])
        half = np.array(box.size) / 2
        o_b = rot.T @ (origin - centre)
        d_b = dirs @ rot
        d_b = np.where(np.abs(d_b) < 1e-12, 1e-12, d_b)
        t1, t2 = (-half - o_b) / d_b, (half - o_b) / d_b
        t_near = np.minimum(t1, t2)
        t_in, t_out = t_near.max(axis=1), np.maximum(t1, t2).min(axis=1)
        hit = (t_in <= t_out) & (t_in > 0) & (t_in < t_best)
        t_best = np.where(hit, t_in, t_best)
        on_top = t_near.argmax(axis=1) == 2
        rgb[hit & on_top] = box.top_rgb
        rgb[hit & ~on_top] = box.side_rgb
    depth = np.where(np.isfinite(t_best), t_best, 0.0).astype(np.float32)
    shape = (intrinsics.height, intrinsics.width)
    return RGBDFrame(
        rgb=rgb.reshape(*shape, 3), depth=depth.reshape(shape), intrinsics=intrinsics, timestamp=0.0
    )


def expected_footprint(box: Box, workspace: Workspace = WS, size: int = SIZE) -> np.ndarray:
    """Cells whose centres lie inside the box's footprint."""
    res = (workspace.x_max - workspace.x_min) / size
    centres = workspace.x_min + (np.arange(size) + 0.5) * res
    cx, cy = np.meshgrid(centres, workspace.y_min + (np.arange(size) + 0.5) * res)
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    lx = (cx - box.x) * c + (cy - box.y) * s
    ly = -(cx - box.x) * s + (cy - box.y) * c
    return (np.abs(lx) <= box.size[0] / 2) & (np.abs(ly) <= box.size[1] / 2)


def tilted_pose() -> np.ndarray:
    """A camera off to the side, looking obliquely (18 deg off vertical) at the workspace centre from
    0.5 m: still dense enough (< 1.34 mm between rays on the table) to fill every cell it sees."""
    pose = np.eye(4)
    pose[:3, :3] = rotation_from_rpy(np.radians([180.0 + 15.0, 10.0, 30.0]))
    centre = np.array([0.0, 0.42, WS.table_z])
    pose[:3, 3] = centre - pose[:3, :3] @ np.array([0.0, 0.0, 0.50])
    return pose


def within_one_pixel(measured: np.ndarray, expected: np.ndarray) -> bool:
    kernel = np.ones((3, 3), np.uint8)
    grown = cv2.dilate(expected.astype(np.uint8), kernel).astype(bool)
    shrunk = cv2.erode(expected.astype(np.uint8), kernel).astype(bool)
    return bool(np.all(measured <= grown) and np.all(shrunk <= measured))


@pytest.mark.parametrize("pose_name", ["cell", "tilted"])
@pytest.mark.parametrize(
    "box",
    [Box(0.05, 0.38, (0.030, 0.020, 0.025)), Box(-0.07, 0.50, (0.045, 0.025, 0.040), yaw=0.6)],
)
def test_box_height_and_footprint(box: Box, pose_name: str) -> None:
    pose = CELL.camera.pose if pose_name == "cell" else tilted_pose()
    frame = raycast_frame([box], pose, CELL.camera.intrinsics)
    hm = make_heightmaps(frame, pose, WS, SIZE)
    footprint = expected_footprint(box)
    measured = hm.depth > box.size[2] / 2
    assert within_one_pixel(measured, footprint), np.argwhere(measured ^ footprint)[:5]
    core = cv2.erode(footprint.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert np.all(np.abs(hm.depth[core] - box.size[2]) < 0.002)
    far = ~cv2.dilate(footprint.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.all(hm.depth[far] < 0.002)  # the bare table around it
    # highest point wins: the top colour, never the side faces a tilted camera also sees
    assert np.all(hm.color[core] == box.top_rgb)


def test_axes_follow_conventions() -> None:
    """A box at +x, -y of the workspace centre lands at high col, low row; pixels map back to it."""
    box = Box(0.10, 0.30, (0.02, 0.02, 0.03))
    pose = CELL.camera.pose
    hm = make_heightmaps(raycast_frame([box], pose, CELL.camera.intrinsics), pose, WS, SIZE)
    rows, cols = np.nonzero(hm.depth > 0.015)
    row, col = int(np.median(rows)), int(np.median(cols))
    assert col > SIZE * 0.8 and row < SIZE * 0.2
    x, y, z = pixel_to_base(row, col, hm)
    assert abs(x - box.x) < 0.002 and abs(y - box.y) < 0.002 and abs(z - (WS.table_z + 0.03)) < 0.001
    assert base_to_pixel(x, y, WS, SIZE) == (row, col)


def test_pixel_round_trip_and_bounds() -> None:
    hm = make_heightmaps(raycast_frame([], CELL.camera.pose, CELL.camera.intrinsics), CELL.camera.pose, WS)
    for row, col in [(0, 0), (223, 223), (17, 200), (111, 5)]:
        x, y, _ = pixel_to_base(row, col, hm)
        assert base_to_pixel(x, y, WS, SIZE) == (row, col)
    assert base_to_pixel(WS.x_max, WS.y_max, WS, SIZE) == (SIZE - 1, SIZE - 1)
    with pytest.raises(TwinError, match="outside the workspace"):
        base_to_pixel(WS.x_max + 0.01, 0.4, WS, SIZE)
    with pytest.raises(TwinError, match="heightmap pixel"):
        pixel_to_base(SIZE, 0, hm)


def test_highest_point_in_a_cell_wins() -> None:
    """Two rays into one cell: the higher point's height and colour win, whichever pixel it is."""
    intr = CameraIntrinsics(width=2, height=1, fx=617.0, fy=617.0, cx=0.5, cy=0.0)
    pose = CELL.camera.pose.copy()
    pose[:2, 3] = pixel_to_base(
        100,
        100,
        make_heightmaps(
            RGBDFrame(np.zeros((1, 2, 3), np.uint8), np.zeros((1, 2), np.float32), intr, 0.0), pose, WS
        ),
    )[:2]
    for high in (0, 1):
        depth = np.full((1, 2), 0.60, np.float32)
        depth[0, high] = 0.57
        rgb = np.zeros((1, 2, 3), np.uint8)
        rgb[0, high] = (255, 0, 0)
        rgb[0, 1 - high] = (0, 0, 255)
        hm = make_heightmaps(RGBDFrame(rgb, depth, intr, 0.0), pose, WS)
        assert np.count_nonzero(hm.depth) == 1
        assert hm.depth[100, 100] == pytest.approx(0.03, abs=1e-5)
        assert tuple(hm.color[100, 100]) == (255, 0, 0)


def test_missing_depth_is_ignored() -> None:
    """Pixels without depth (0 or NaN) contribute nothing: cells they alone fed stay empty, every
    other cell is exactly what the complete frame gives."""
    box = Box(0.0, 0.42, (0.03, 0.03, 0.03))
    pose = CELL.camera.pose
    frame = raycast_frame([box], pose, CELL.camera.intrinsics)
    full = make_heightmaps(frame, pose, WS)
    frame.depth[:, :200] = 0.0  # a band the camera did not measure (Base x < about -0.1 m)
    frame.depth[230:250, 300:340] = np.nan  # and invalid readings on the box
    holes = make_heightmaps(frame, pose, WS)
    assert np.all(np.isfinite(holes.depth)) and holes.depth.min() >= 0.0
    assert np.all(holes.depth[:, :10] == 0) and np.all(holes.color[:, :10] == 0)  # nothing seen: empty
    same = holes.depth == full.depth
    assert np.all(same | (holes.depth == 0))
    lost = np.argwhere(~same)
    assert np.count_nonzero(full.depth[~same] > 0.02) > 100  # the box lost the cells under the NaNs
    # and only those: image rows 230..249 x cols 300..339 at 0.57 m span Base y 0.4117..0.4292,
    # x -0.0185..0.0176, i.e. heightmap rows 105..118, cols 98..125
    on_box = lost[lost[:, 1] > 30]
    assert on_box[:, 0].min() >= 105 and on_box[:, 0].max() <= 118
    assert on_box[:, 1].min() >= 98 and on_box[:, 1].max() <= 125
    empty = make_heightmaps(RGBDFrame(frame.rgb, np.zeros_like(frame.depth), frame.intrinsics, 0.0), pose, WS)
    assert not empty.depth.any() and not empty.color.any()


def test_points_below_table_clip_and_above_box_drop() -> None:
    pose = CELL.camera.pose
    frame = raycast_frame([], pose, CELL.camera.intrinsics, table_z=WS.table_z - 0.01)
    assert not make_heightmaps(frame, pose, WS).depth.any()  # 1 cm below the table: clipped to 0
    high = Box(0.0, 0.42, (0.03, 0.03, WS.z_max - WS.table_z + 0.02))
    hm = make_heightmaps(raycast_frame([high], pose, CELL.camera.intrinsics), pose, WS)
    assert hm.depth.max() < 0.01  # a tall thing above z_max is not a heightmap point


def test_bad_inputs_raise_one_line_errors() -> None:
    frame = raycast_frame([], CELL.camera.pose, CELL.camera.intrinsics)
    with pytest.raises(TwinError, match="camera_pose shape"):
        make_heightmaps(frame, np.eye(3), WS)
    with pytest.raises(TwinError, match="heightmap size 0"):
        make_heightmaps(frame, CELL.camera.pose, WS, size=0)
    bad = RGBDFrame(frame.rgb[:10], frame.depth, frame.intrinsics, 0.0)
    with pytest.raises(TwinError, match="frame shapes"):
        make_heightmaps(bad, CELL.camera.pose, WS)


def test_changed_pixels_counts_a_moved_box_and_ignores_small_and_huge_changes() -> None:
    pose = CELL.camera.pose
    box = Box(0.0, 0.42, (0.025, 0.025, 0.03))
    moved = Box(0.05, 0.42, (0.025, 0.025, 0.03))  # pushed 5 cm: footprints do not overlap
    before = make_heightmaps(raycast_frame([box], pose, CELL.camera.intrinsics), pose, WS).depth
    after = make_heightmaps(raycast_frame([moved], pose, CELL.camera.intrinsics), pose, WS).depth
    two_footprints = np.count_nonzero(expected_footprint(box)) + np.count_nonzero(expected_footprint(moved))
    assert changed_pixels(before, after) == pytest.approx(two_footprints, rel=0.1)
    assert scene_changed(before, after, resolution=(WS.x_max - WS.x_min) / SIZE)
    assert changed_pixels(before, before + 0.009) == 0  # under 1 cm everywhere: nothing changed
    assert changed_pixels(before, before + 0.5) == 0  # over 30 cm: a glitch, not the scene
    assert not scene_changed(before, before + 0.009, resolution=(WS.x_max - WS.x_min) / SIZE)
    with pytest.raises(TwinError, match="differ"):
        changed_pixels(before, before[:10])


def test_push_threshold_keeps_the_area_across_resolutions() -> None:
    assert push_change_threshold(0.30 / 224) == PUSH_CHANGE_PIXELS
    assert push_change_threshold(0.30 / 112) == 75  # pixels 4x the area: a quarter of the count
    with pytest.raises(TwinError, match="resolution"):
        push_change_threshold(0.0)


def test_box_through_the_d415_noise_model_keeps_height_and_footprint() -> None:
    """The same measurement on a noisy frame (D415 RMS law, occlusion holes, edge dropout)."""
    box = Box(0.03, 0.45, (0.030, 0.020, 0.025), yaw=0.3)
    pose = CELL.camera.pose
    frame = raycast_frame([box], pose, CELL.camera.intrinsics)
    frame.depth[:] = D415DepthNoise(CELL.camera.baseline, CELL.camera.fx, seed=4).apply(frame.depth)
    hm = make_heightmaps(frame, pose, WS, SIZE)
    footprint = expected_footprint(box)
    assert within_one_pixel(hm.depth > box.size[2] / 2, footprint)
    core = cv2.erode(footprint.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert abs(float(np.median(hm.depth[core])) - box.size[2]) < 0.001
    assert np.percentile(np.abs(hm.depth[core] - box.size[2]), 95) < 0.002
