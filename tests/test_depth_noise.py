"""The D415 depth-noise model: the RMS law, stereo-occlusion holes, edge and dark dropout, seeds."""

from __future__ import annotations

import numpy as np
import pytest

from twin.errors import TwinError
from twin.perception.depth_noise import D415DepthNoise

SHAPE = (480, 640)


def plane(z: float) -> np.ndarray:
    return np.full(SHAPE, z, np.float32)


def step_scene() -> np.ndarray:
    """A 3 cm block (rows 200..299, cols 300..399) 0.57 m from the camera over a table at 0.60 m."""
    depth = plane(0.60)
    depth[200:300, 300:400] = 0.57
    return depth


@pytest.mark.parametrize(("z", "expected_mm"), [(0.4, 0.38), (0.6, 0.85), (0.8, 1.5)])
def test_noise_rms_follows_the_d415_law(z: float, expected_mm: float) -> None:
    model = D415DepthNoise(seed=1, occlusion=False, edge_dropout=0.0)
    noisy = model.apply(plane(z))
    law = z**2 * 0.08 / (617.0 * 0.055)
    assert law * 1000 == pytest.approx(expected_mm, rel=0.03)  # the facts file's figures
    measured = float(np.sqrt(np.mean((noisy[noisy > 0] - z) ** 2)))
    assert measured == pytest.approx(law, rel=0.10)
    assert abs(float(np.mean(noisy - z))) < law * 0.02  # unbiased


def test_same_seed_same_noise_other_seed_other_noise() -> None:
    depth = step_scene()
    a = D415DepthNoise(seed=7).apply(depth)
    b = D415DepthNoise(seed=7).apply(depth)
    c = D415DepthNoise(seed=8).apply(depth)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    model = D415DepthNoise(seed=7)
    assert not np.array_equal(model.apply(depth), model.apply(depth))  # the stream moves on


def test_stereo_occlusion_band_left_of_a_nearer_object_and_at_the_image_edge() -> None:
    noisy = D415DepthNoise(seed=0, edge_dropout=0.0).apply(step_scene())
    holes = noisy == 0
    # disparity 617 * 0.055 / z: 59.54 px on the block, 56.56 px on the table, 2.98 px apart
    assert holes[200:300, 298:300].all()  # the 2 table columns just left of the block
    assert not holes[200:300, 300:400].any()  # the block itself
    assert not holes[200:300, 400:403].any()  # nothing on its right side
    assert not holes[200:300, 290:298].any()
    assert holes[:, :57].all() and not holes[:, 57:60][:150].any()  # the left invalid band
    assert not holes[:150, 60:].any()  # rows above the block are complete


def test_edge_dropout_hits_only_pixels_next_to_a_step() -> None:
    depth = step_scene()
    all_edges = D415DepthNoise(seed=0, occlusion=False, edge_dropout=1.0).apply(depth) == 0
    none = D415DepthNoise(seed=0, occlusion=False, edge_dropout=0.0).apply(depth) == 0
    assert not none.any()
    assert all_edges[200:300, 299:301].all() and all_edges[200:300, 399:401].all()
    assert all_edges[199:201, 300:400].all()
    assert not all_edges[202:298, 302:398].any() and not all_edges[:190].any()
    some = D415DepthNoise(seed=0, occlusion=False).apply(depth) == 0
    share = some.sum() / all_edges.sum()
    assert 0.2 < share < 0.4  # the default dropout probability is 0.3


def test_dark_pixels_drop_out_only_when_asked_and_missing_depth_stays_missing() -> None:
    depth = plane(0.6)
    depth[10:20, 100:110] = 0.0
    depth[30:40, 100:110] = np.nan
    rgb = np.full(SHAPE + (3,), 200, np.uint8)
    rgb[300:350, 300:350] = 5
    plain = D415DepthNoise(seed=0, occlusion=False).apply(depth, rgb)
    assert (plain[300:350, 300:350] > 0).all()  # dark pixels keep their depth by default
    dark = D415DepthNoise(seed=0, occlusion=False, dark_threshold=30, dark_dropout=1.0).apply(depth, rgb)
    assert (dark[300:350, 300:350] == 0).all() and (dark[200:250, 300:350] > 0).all()
    assert (plain[10:20, 100:110] == 0).all() and (plain[30:40, 100:110] == 0).all()
    with pytest.raises(TwinError, match="needs rgb"):
        D415DepthNoise(dark_threshold=30).apply(depth)


def test_depth_unit_rounds_and_bad_parameters_raise() -> None:
    noisy = D415DepthNoise(seed=0, occlusion=False, edge_dropout=0.0, depth_unit=0.001).apply(plane(0.6))
    assert np.allclose(noisy * 1000, np.round(noisy * 1000), atol=1e-3)
    with pytest.raises(TwinError, match="baseline = 0"):
        D415DepthNoise(baseline=0)
    with pytest.raises(TwinError, match="edge_dropout = 1.5"):
        D415DepthNoise(edge_dropout=1.5)
    with pytest.raises(TwinError, match=r"depth image shape \(4,\)"):
        D415DepthNoise().apply(np.zeros(4))


def test_occlusion_holes_match_a_brute_force_stereo_check() -> None:
    """Many blocks at many depths (steps of 1..20 px of disparity): the holes are exactly the pixels
    whose right-imager match some nearer pixel covers, tested here for every shift."""
    rng = np.random.default_rng(11)
    depth = plane(0.62)
    for _ in range(40):
        r, c = rng.integers(0, 440), rng.integers(0, 600)
        depth[r : r + rng.integers(5, 40), c : c + rng.integers(3, 40)] = rng.uniform(0.35, 0.61)
    depth[100:110, 100:300] = 0.0  # and a hole already there
    holes = D415DepthNoise(seed=0, edge_dropout=0.0).apply(depth) == 0
    valid = depth > 0
    disparity = np.where(valid, 617.0 * 0.055 / np.where(valid, depth, 1.0), 0.0)
    expected = ~valid | (np.arange(640)[None, :] < disparity)
    for k in range(1, 640):
        expected[:, :-k] |= (disparity[:, k:] - k >= disparity[:, :-k]) & valid[:, :-k]
    assert np.array_equal(holes, expected)
    assert expected[:, 100:].sum() > 1000  # the scene really has occlusion bands
