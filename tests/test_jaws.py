"""Where the open jaws land: the plates' footprint on the heightmap and the landing height that limits
a grasp's descent (twin.perception.jaws)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.motion import MotionParams
from twin.perception.jaws import (
    LANDING_MARGIN,
    LANDING_MIN_PIXELS,
    OPEN_GAP,
    clear_grasp_rotations,
    jaw_landing_height,
    open_jaw_footprint,
    tcp_floor_height,
)

RES = 0.3 / 224
SHAPE = (224, 224)
CENTRE = (112, 112)


def px(metres: float) -> int:
    return int(round(metres / RES))


def test_footprint_is_two_plates_beside_the_gap_along_phi() -> None:
    footprint = open_jaw_footprint(SHAPE, CENTRE, 0.0, RES)  # closing along +x = columns
    rows, cols = np.nonzero(footprint)
    offsets = cols - CENTRE[1]
    assert np.all(np.abs(offsets) >= px(OPEN_GAP / 2) - 1)  # nothing in the gap
    assert offsets.min() < 0 < offsets.max()  # a plate on each side
    assert np.ptp(rows) == pytest.approx(px(0.019), abs=2)  # 19 mm wide across the closing axis
    turned = open_jaw_footprint(SHAPE, CENTRE, np.pi / 2, RES)
    np.testing.assert_array_equal(turned, footprint.T)  # phi = 90 deg closes along rows (Base y)


def test_margin_grows_the_plates_outwards_and_sideways_but_not_into_the_gap() -> None:
    plain = open_jaw_footprint(SHAPE, CENTRE, 0.0, RES)
    grown = open_jaw_footprint(SHAPE, CENTRE, 0.0, RES, margin=0.003)
    assert np.all(grown[plain])
    assert grown.sum() > plain.sum() * 1.2
    gap = np.abs(np.arange(SHAPE[1]) - CENTRE[1]) < px(OPEN_GAP / 2) - 1
    assert not grown[:, gap].any()


def test_landing_height_sees_an_object_corner_under_a_plate_but_not_a_few_noisy_pixels() -> None:
    depth = np.zeros(SHAPE, np.float32)
    assert jaw_landing_height(depth, CENTRE, 0.0, RES) == 0.0
    plate = np.argwhere(open_jaw_footprint(SHAPE, CENTRE, 0.0, RES))
    noisy = depth.copy()
    for row, col in plate[:LANDING_MIN_PIXELS - 1]:
        noisy[row, col] = 0.05
    assert jaw_landing_height(noisy, CENTRE, 0.0, RES) == 0.0
    corner = depth.copy()
    outer_col = CENTRE[1] + px(OPEN_GAP / 2 + 0.0275)  # the right plate's outer edge
    corner[CENTRE[0]:CENTRE[0] + 3, outer_col - 2:outer_col + 1] = 0.03  # a 3 x 3 pixel corner
    assert jaw_landing_height(corner, CENTRE, 0.0, RES) == pytest.approx(0.03)


def test_landing_height_counts_what_lies_just_beyond_the_plates_outline() -> None:
    depth = np.zeros(SHAPE, np.float32)
    beyond = CENTRE[1] + px(OPEN_GAP / 2 + 0.0275) + 1  # one pixel past the plate's outer edge
    depth[CENTRE[0] - 2:CENTRE[0] + 3, beyond:beyond + px(LANDING_MARGIN) - 1] = 0.025
    assert not open_jaw_footprint(SHAPE, CENTRE, 0.0, RES)[depth > 0].any()
    assert jaw_landing_height(depth, CENTRE, 0.0, RES) == pytest.approx(0.025)


def test_an_object_between_the_plates_does_not_raise_the_landing() -> None:
    depth = np.zeros(SHAPE, np.float32)
    half = px(0.028 / 2)  # a 28 mm block centred between the open jaws
    depth[CENTRE[0] - half:CENTRE[0] + half, CENTRE[1] - half:CENTRE[1] + half] = 0.025
    assert jaw_landing_height(depth, CENTRE, 0.0, RES) == 0.0


def test_clear_rotations_close_across_a_long_block_never_along_it() -> None:
    depth = np.zeros(SHAPE, np.float32)
    half_long, half_short = px(0.040 / 2), px(0.020 / 2)  # 40 mm along x (columns), 20 mm along y
    depth[CENTRE[0] - half_short:CENTRE[0] + half_short, CENTRE[1] - half_long:CENTRE[1] + half_long] = 0.02
    allowed = np.zeros(SHAPE, bool)
    allowed[CENTRE] = True
    clear = clear_grasp_rotations(depth, allowed, 16, RES, MotionParams().grasp_tcp_height)
    assert clear.shape == (16, *SHAPE) and not clear[:, ~allowed].any()
    rotations = set(np.flatnonzero(clear[:, CENTRE[0], CENTRE[1]]))
    assert {4, 12} <= rotations  # closing along y, across the 20 mm side
    assert not rotations & {0, 1, 7, 8, 9, 15}  # along the 40 mm side a plate lands on the block


def test_clear_rotations_agree_with_the_landing_height_the_cell_uses() -> None:
    rng = np.random.default_rng(0)
    depth = np.zeros(SHAPE, np.float32)
    for _ in range(12):  # blocks of random size and height
        r, c = rng.integers(20, 200, size=2)
        h, w = rng.integers(10, 30, size=2)
        depth[r:r + h, c:c + w] = rng.uniform(0.015, 0.04)
    allowed = depth > 0.01
    params = MotionParams()
    clear = clear_grasp_rotations(depth, allowed, 16, RES, params.grasp_tcp_height)
    for row, col in np.argwhere(allowed)[::37]:
        for k in range(16):
            landing = jaw_landing_height(depth, (row, col), 2 * np.pi * k / 16, RES)
            reaches = tcp_floor_height(landing) <= params.grasp_tcp_height(depth[row, col]) + 1e-9
            assert clear[k, row, col] == reaches, (row, col, k)


def test_at_an_object_cut_by_the_maps_border_rotations_along_the_border_come_first() -> None:
    """A 40 x 20 mm block whose outer half lies past the right border: the map shows only the 20 mm
    inside. A plate past the border may come down on the unseen half, so closing across the border
    is left out while closing along it (across the block's 20 mm) is clear; a square block as wide
    as the opening leaves no such rotation, and then the outside counts as bare table again."""
    depth = np.zeros(SHAPE, np.float32)
    half_short = px(0.020 / 2)
    row, inside = CENTRE[0], px(0.020)
    depth[row - half_short:row + half_short, SHAPE[1] - inside:] = 0.02
    centre = (row, SHAPE[1] - inside // 2)  # the visible part's centre, as the centre mask finds it
    allowed = np.zeros(SHAPE, bool)
    allowed[centre] = True

    def clear_at_centre(depth_hm: np.ndarray) -> set[int]:
        clear = clear_grasp_rotations(depth_hm, allowed, 16, RES, MotionParams().grasp_tcp_height)
        return set(np.flatnonzero(clear[:, centre[0], centre[1]]))

    rotations = clear_at_centre(depth)
    assert {4, 12} <= rotations and not rotations & {0, 8}
    assert jaw_landing_height(depth, centre, 0.0, RES) == 0.0  # the planner: bare table past the border
    wide = np.zeros(SHAPE, np.float32)
    half = px(0.034 / 2)
    wide[row - half:row + half, SHAPE[1] - inside:] = 0.02  # 34 mm across: too wide along the border
    fallback = clear_at_centre(wide)
    assert fallback and fallback <= {0, 1, 7, 8, 9, 15}
