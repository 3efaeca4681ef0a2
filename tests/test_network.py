"""The Q-network's rotation machinery: 16 rotations in one batch, exact 90-degree equivariance, and
the bin -> angle convention of twin/types.py (bin k acts along phi_k = k * 2 pi / 16)."""

import math

import pytest
import torch

from twin.errors import ConfigError
from twin.learning.network import PushGraspNet, QNetwork, rotate_maps

torch.set_num_threads(1)


def _scene(size: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """An asymmetric scene: a tall block and a thin bar off-centre, with different colours."""
    color = torch.zeros(1, 3, size, size)
    depth = torch.zeros(1, 1, size, size)
    depth[0, 0, 10:22, 30:38] = 0.03
    color[0, 0, 10:22, 30:38] = 0.9
    depth[0, 0, 40:44, 12:40] = 0.015
    color[0, 1, 40:44, 12:40] = 0.7
    return color, depth


@pytest.mark.parametrize(("backbone", "border"), [("fast", "zeros"), ("fast", "extended")])
def test_input_rotated_90_degrees_gives_maps_rotated_and_shifted_by_four_bins(backbone, border):
    torch.manual_seed(0)
    net = QNetwork(backbone, border=border).eval()
    color, depth = _scene()
    # Rotating the scene by +90 deg (Base +x -> +y) is rot90 by -1 in [row, col] with row ~ y, col ~ x.
    rotated = [torch.rot90(t, -1, (-2, -1)) for t in (color, depth)]
    with torch.no_grad():
        q = net(color, depth)
        q_rot = net(*rotated)
    assert q.shape == (1, 16, 64, 64)
    expected = torch.rot90(torch.roll(q, 4, dims=1), -1, (-2, -1))
    interior = (..., slice(8, -8), slice(8, -8))
    error = (expected - q_rot)[interior].abs().max()
    assert error < 1e-4 * max(1.0, float(q.abs().max()))
    # ... and the maps really depend on the rotation (a shift by the wrong number of bins fails).
    wrong = torch.rot90(torch.roll(q, -4, dims=1), -1, (-2, -1))
    assert (wrong - q_rot)[interior].abs().max() > 100 * error + 1e-6


def test_rotation_bin_k_presents_direction_phi_k_along_the_trunk_axis():
    """A bar along world direction phi (from +x towards +y) lies along +col after the rotation of
    its bin, so bin k's map scores actions along phi_k."""
    size = 65
    centre = size // 2
    for k in (2, 4, 7):
        phi = 2 * math.pi * k / 16
        image = torch.zeros(1, 1, size, size)
        for t in range(-20, 21):
            col, row = centre + t * math.cos(phi), centre + t * math.sin(phi)
            image[0, 0, round(row), round(col)] = 1.0
        out = rotate_maps(image, torch.tensor([phi]))[0, 0]
        along_col = out[centre - 1:centre + 2, centre - 15:centre + 16].sum()
        along_row = out[centre - 15:centre + 16, centre - 1:centre + 2].sum()
        assert along_col > 3 * along_row


def test_requested_rotations_match_the_full_batch():
    torch.manual_seed(1)
    net = QNetwork("fast").eval()
    color, depth = _scene()
    with torch.no_grad():
        full = net(color, depth)
        some = net(color, depth, [3, 11])
    torch.testing.assert_close(some[0], full[0, [3, 11]], atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("border", ["zeros", "table"])
def test_rows_naming_their_image_equal_rows_that_repeat_it(border):
    """The learner scores a grasp's image at two rotations from one prepared copy; the maps and the
    gradient must be those of two separate rows."""
    torch.manual_seed(2)
    net = QNetwork("fast", border=border)
    color, depth = _scene()
    color, depth = torch.cat([color, color.flip(-1)]), torch.cat([depth, depth.flip(-1)])
    rotations, images = [3, 11, 5], [0, 0, 1]
    repeated = net.forward_rows(color[images], depth[images], rotations)
    repeated[:, 20, 30].sum().backward()
    expected = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    named = net.forward_rows(color, depth, rotations, images)
    named[:, 20, 30].sum().backward()
    torch.testing.assert_close(named, repeated, atol=0, rtol=0)
    for grad, want in zip([p.grad for p in net.parameters()], expected, strict=True):
        torch.testing.assert_close(grad, want, atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError, match="3 rotations for 2 rows"):
        net.forward_rows(color, depth, rotations)


@pytest.mark.parametrize("border", ["table", "extended"])
def test_an_empty_table_scores_alike_away_from_the_corners_only_with_the_extended_border(border):
    """Nothing on the table: every pixel is the same scene, so any edge in the Q-map is the trunk's own
    zero padding, the spot the no-mask policy kept grasping. (What remains with "extended": at the
    map's corners a turned map is rotated back with zeros beyond the padded square.)"""
    torch.manual_seed(3)
    net = QNetwork("fast", border=border).eval()
    color = torch.full((1, 3, 64, 64), 0.4)
    depth = torch.zeros(1, 1, 64, 64)
    with torch.no_grad():
        q = net(color, depth)[0]
    deviation = (q - q[:, 32, 32, None, None]).abs()
    interior = float(deviation[:, 8:-8, 8:-8].max())
    if border == "extended":
        assert interior < 1e-5
        assert float(deviation[[0, 4, 8, 12]].max()) < 1e-5  # a quarter turn has no corners to fill
    else:
        assert interior > 1e-3


def test_densenet121_backbone_builds_and_runs_on_a_small_map():
    torch.manual_seed(0)
    net = QNetwork("densenet121").eval()
    assert 6.9e6 < sum(p.numel() for p in net.trunk.color_trunk.parameters()) < 7.1e6
    color, depth = _scene(64)
    with torch.no_grad():
        q = net(color, depth, [0, 5])
    assert q.shape == (1, 2, 64, 64) and torch.isfinite(q).all()


def test_push_grasp_net_gives_one_map_per_rotation_for_each_primitive():
    net = PushGraspNet("fast").eval()
    with torch.no_grad():
        out = net(*_scene())
    assert set(out) == {"push", "grasp"}
    assert all(q.shape == (1, 16, 64, 64) for q in out.values())


def test_unknown_backbone_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown backbone 'resnet'"):
        QNetwork("resnet")
