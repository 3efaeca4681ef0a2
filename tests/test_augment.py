"""The square's symmetries move maps, pixels and rotation bins consistently, and the network's own
rotation convention agrees with them (a replayed sample under a symmetry keeps its meaning)."""

import math

import numpy as np
import pytest
import torch

from twin.learning.augment import SYMMETRIES, Symmetry
from twin.learning.network import QNetwork

SIZE, BINS = 32, 16


def test_the_eight_symmetries_are_distinct():
    image = np.arange(SIZE * SIZE).reshape(SIZE, SIZE)
    assert len({sym.maps(image).tobytes() for sym in SYMMETRIES}) == 8


@pytest.mark.parametrize("symmetry", SYMMETRIES)
def test_a_pixel_keeps_its_value(symmetry: Symmetry):
    image = np.random.default_rng(0).random((SIZE, SIZE, 3))
    moved = symmetry.maps(image)
    for pixel in [(0, 0), (3, 17), (31, 5), (20, 20)]:
        np.testing.assert_array_equal(moved[symmetry.pixel(pixel, SIZE)], image[pixel])


@pytest.mark.parametrize("symmetry", SYMMETRIES)
@pytest.mark.parametrize("rotation", [0, 2, 4, 6, 8, 10, 12, 14])
def test_a_direction_turns_with_its_rotation_bin(symmetry: Symmetry, rotation: int):
    """A step along bin k's angle (phi from +col towards +row) lands where the mapped bin points."""
    phi = 2 * math.pi * rotation / BINS
    start = (12, 12)
    step = (round(6 * math.sin(phi) / max(abs(math.sin(phi)), abs(math.cos(phi)))),
            round(6 * math.cos(phi) / max(abs(math.sin(phi)), abs(math.cos(phi)))))
    end = (start[0] + step[0], start[1] + step[1])
    (r0, c0), (r1, c1) = symmetry.pixel(start, SIZE), symmetry.pixel(end, SIZE)
    mapped = 2 * math.pi * symmetry.rotation(rotation, BINS) / BINS
    assert math.atan2(r1 - r0, c1 - c0) % (2 * math.pi) == pytest.approx(mapped % (2 * math.pi), abs=1e-9)


QUARTER_TURNS = [s for s in SYMMETRIES if (s.transpose + s.flip_rows + s.flip_cols) % 2 == 0]


@pytest.mark.parametrize("symmetry", QUARTER_TURNS)
def test_the_network_turns_with_the_quarter_turns(symmetry: Symmetry):
    """Under a quarter turn the network's maps are the same maps, moved and re-binned as the symmetry
    says: so a sample replayed under a symmetry is labelled at the right pixel and rotation."""
    torch.manual_seed(0)
    net = QNetwork("fast", BINS, border="table").eval()
    rng = np.random.default_rng(1)
    color = rng.random((64, 64, 3)).astype(np.float32)
    depth = (rng.random((64, 64)) * 0.03).astype(np.float32)

    def q_of(c: np.ndarray, d: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.from_numpy(c.copy()).permute(2, 0, 1)[None],
                       torch.from_numpy(d.copy())[None, None])[0].numpy()

    original = q_of(color, depth)
    turned = q_of(symmetry.maps(color), symmetry.maps(depth))
    for rotation in (0, 3, 9):
        for pixel in [(10, 40), (31, 31), (50, 7)]:
            row, col = symmetry.pixel(pixel, 64)
            assert turned[symmetry.rotation(rotation, BINS), row, col] == pytest.approx(
                original[rotation, pixel[0], pixel[1]], abs=1e-4)
