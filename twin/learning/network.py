"""The fully convolutional Q-networks: one Q value per heightmap pixel for each of 16 gripper angles.

Rotation (VPG's trick): for rotation bin k (phi_k = k * 2 pi / R) the heightmaps are rotated so that
world direction phi_k lies along the trunk's +col axis, the trunk scores "act here along +col", and
the score map is rotated back. All requested rotations of all inputs go through the trunk as ONE
batch. Rotating uses `affine_grid`/`grid_sample` about the centre of a padded square (padded to the
diagonal so that no object is cut off at any angle), so a 90 degree input rotation reproduces the
maps exactly, shifted by R/4 bins.

Backbones:
- `fast` (default): works at half the heightmap resolution; two stride-2 convolutions then dilated
  3x3 convolutions; output stride 8 pixels of the 224 map (~1 cm), like VPG's DenseNet at 2x zoom.
  About 37k parameters per primitive; fits a 2-core CPU (see bench/bench_decision.py).
- `densenet121`: the paper's trunk (DenseNet-121 features, 1024 channels at stride 32), one for
  colour and one for depth, concatenated, then BN-ReLU-1x1(64)-BN-ReLU-1x1(1) as in VPG. Written
  here in torch; module names follow torchvision's so a local torchvision state_dict file loads
  (`trunk_weights`); nothing is ever downloaded.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from twin.errors import ConfigError

NUM_ROTATIONS = 16
BACKBONES = ("fast", "densenet121")
PRIMITIVES = ("push", "grasp")

# Input normalisation (VPG): colour with the ImageNet statistics, depth with mean 1 cm, std 3 cm.
COLOR_MEAN = (0.485, 0.456, 0.406)
COLOR_STD = (0.229, 0.224, 0.225)
DEPTH_MEAN = 0.01
DEPTH_STD = 0.03


def rotation_theta(angles: torch.Tensor) -> torch.Tensor:
    """(N,) radians -> (N, 2, 3) affine matrices that sample the input at R(angle) p.

    With output[p] = input[R(phi) p] (coordinates (col, row) ~ (x, y), centre origin), world
    direction phi appears along +col in the output.
    """
    cos, sin = torch.cos(angles), torch.sin(angles)
    zeros = torch.zeros_like(angles)
    return torch.stack([torch.stack([cos, -sin, zeros], -1), torch.stack([sin, cos, zeros], -1)], -2)


def rotate_maps(maps: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Rotate square maps (N, C, S, S) by sampling at R(angle) p about the centre (zeros outside)."""
    grid = F.affine_grid(rotation_theta(angles).to(maps.dtype), list(maps.shape), align_corners=False)
    return F.grid_sample(maps, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


class FastTrunk(nn.Module):
    """Small FCN: 4 channels (RGB + depth) at stride 1 -> 1 Q channel at stride 4 of its input."""

    stride = 4
    input_scale = 0.5  # runs on the 2x average-pooled heightmaps

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(4, 24, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(24, width, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=2, dilation=2), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=4, dilation=4), nn.ReLU(inplace=True),
        )
        self.head = nn.Sequential(nn.Conv2d(width, width, 1), nn.ReLU(inplace=True), nn.Conv2d(width, 1, 1))

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(torch.cat([color, depth], 1)))


class _DenseLayer(nn.Module):
    def __init__(self, in_channels: int, growth: int, bottleneck: int = 4) -> None:
        super().__init__()
        self.norm1 = nn.BatchNorm2d(in_channels)
        self.relu1 = nn.ReLU(inplace=True)
        self.conv1 = nn.Conv2d(in_channels, bottleneck * growth, 1, bias=False)
        self.norm2 = nn.BatchNorm2d(bottleneck * growth)
        self.relu2 = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(bottleneck * growth, growth, 3, padding=1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        new = self.conv2(self.relu2(self.norm2(self.conv1(self.relu1(self.norm1(x))))))
        return torch.cat([x, new], 1)


class _Transition(nn.Sequential):
    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.add_module("norm", nn.BatchNorm2d(in_channels))
        self.add_module("relu", nn.ReLU(inplace=True))
        self.add_module("conv", nn.Conv2d(in_channels, out_channels, 1, bias=False))
        self.add_module("pool", nn.AvgPool2d(2, stride=2))


class DenseNet121Features(nn.Module):
    """DenseNet-121 feature extractor (blocks 6-12-24-16, growth 32): 3 channels -> 1024 at stride 32."""

    def __init__(self) -> None:
        super().__init__()
        growth, channels = 32, 64
        self.features = nn.Sequential()
        self.features.add_module("conv0", nn.Conv2d(3, channels, 7, stride=2, padding=3, bias=False))
        self.features.add_module("norm0", nn.BatchNorm2d(channels))
        self.features.add_module("relu0", nn.ReLU(inplace=True))
        self.features.add_module("pool0", nn.MaxPool2d(3, stride=2, padding=1))
        for block_index, layers in enumerate((6, 12, 24, 16), start=1):
            block = nn.Sequential()
            for layer_index in range(1, layers + 1):
                block.add_module(f"denselayer{layer_index}", _DenseLayer(channels, growth))
                channels += growth
            self.features.add_module(f"denseblock{block_index}", block)
            if block_index != 4:
                self.features.add_module(f"transition{block_index}", _Transition(channels, channels // 2))
                channels //= 2
        self.features.add_module("norm5", nn.BatchNorm2d(channels))
        self.out_channels = channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


class DenseNetTrunk(nn.Module):
    """VPG's trunk: DenseNet-121 on colour and on depth (copied to 3 channels), then a 1x1 head."""

    stride = 32
    input_scale = 1.0

    def __init__(self, weights: Path | None = None) -> None:
        super().__init__()
        self.color_trunk = DenseNet121Features()
        self.depth_trunk = DenseNet121Features()
        if weights is not None:
            self._load_local_weights(Path(weights))
        channels = 2 * self.color_trunk.out_channels
        self.head = nn.Sequential(
            nn.BatchNorm2d(channels), nn.ReLU(inplace=True), nn.Conv2d(channels, 64, 1, bias=False),
            nn.BatchNorm2d(64), nn.ReLU(inplace=True), nn.Conv2d(64, 1, 1, bias=False),
        )

    def _load_local_weights(self, path: Path) -> None:
        if not path.is_file():
            raise ConfigError(f"densenet121 weights file {path} does not exist")
        state = torch.load(path, map_location="cpu", weights_only=True)
        features = {k: v for k, v in state.items() if k.startswith("features.")}
        if not features:
            raise ConfigError(f"{path}: no 'features.*' tensors; expected a densenet121 state_dict")
        for trunk in (self.color_trunk, self.depth_trunk):
            trunk.load_state_dict(features, strict=True)

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        depth3 = depth.expand(-1, 3, -1, -1)
        return self.head(torch.cat([self.color_trunk(color), self.depth_trunk(depth3)], 1))


def make_trunk(backbone: str, trunk_weights: Path | None = None) -> nn.Module:
    if backbone == "fast":
        if trunk_weights is not None:
            raise ConfigError("trunk weights can only be loaded into the densenet121 backbone")
        return FastTrunk()
    if backbone == "densenet121":
        return DenseNetTrunk(trunk_weights)
    raise ConfigError(f"unknown backbone {backbone!r}; expected one of {list(BACKBONES)}")


BORDERS = ("zeros", "table", "extended")


def table_colour(color: torch.Tensor) -> torch.Tensor:
    """(B, 3, 1, 1): each heightmap's median colour, the table's (objects cover a minority of it)."""
    return color.flatten(2).median(dim=-1).values[..., None, None]


class QNetwork(nn.Module):
    """Q-maps of one primitive: heightmaps (B, H, W) -> (B, K, H, W) for the K requested rotations.

    `border` is what the trunk sees beyond the heightmap (the padding to the diagonal and the corners
    a rotation brings in): "zeros" (VPG) is black at table height, which the trunk reads as an
    object's edge all around the map (the untrained and the no-mask policies then act on the
    border); "table" continues the table's own colour at its height. "extended" is "table", and the
    trunk's convolutions pad by repeating their input's edge instead of with zeros: the padded square
    is table there, so no convolution reads a zero the scene does not have (with zero padding the
    no-mask policy's untrained argmax fell within 10 px of the map's edge for 8 of 12 seeds, 5 of 12
    with this; the band is 17 % of the map). The map's corners at turns other than quarter turns
    still blend with zeros where the score map is rotated back.
    """

    def __init__(self, backbone: str = "fast", num_rotations: int = NUM_ROTATIONS,
                 trunk_weights: Path | None = None, border: str = "zeros") -> None:
        super().__init__()
        if border not in BORDERS:
            raise ConfigError(f"border {border!r}: expected one of {list(BORDERS)}")
        self.backbone = backbone
        self.num_rotations = num_rotations
        self.border = border
        self.trunk = make_trunk(backbone, trunk_weights)
        if border == "extended":
            for conv in self.trunk.modules():
                if isinstance(conv, nn.Conv2d) and any(conv.padding):
                    conv.padding_mode = "replicate"
        self.channels_last = False  # set by twin.learning.device.prepare_model
        self.register_buffer("color_mean", torch.tensor(COLOR_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("color_std", torch.tensor(COLOR_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, color: torch.Tensor, depth: torch.Tensor,
                rotations: Sequence[int] | None = None) -> torch.Tensor:
        """color (B, 3, H, W) in [0, 1], depth (B, 1, H, W) metres above the table (H == W)."""
        rotations = list(range(self.num_rotations)) if rotations is None else list(rotations)
        batch = depth.shape[0]
        per_row = torch.arange(batch, device=depth.device).repeat_interleave(len(rotations))
        q = self._score(*self._prepare(color, depth), per_row, rotations * batch, depth.shape[-1])
        return q.reshape(batch, len(rotations), *q.shape[-2:])

    def forward_rows(self, color: torch.Tensor, depth: torch.Tensor,
                     rotations: Sequence[int], images: Sequence[int] | None = None) -> torch.Tensor:
        """One map per row: row i scored at rotation bin rotations[i] -> (N, H, W). The learner's
        minibatches use it, each sample at its own executed rotation. With `images`, row i is input
        image images[i] (one image scored at several rotations is prepared once)."""
        rows = list(range(depth.shape[0])) if images is None else list(images)
        if len(rotations) != len(rows):
            raise ValueError(f"{len(rotations)} rotations for {len(rows)} rows; expected one per row")
        index = torch.tensor(rows, dtype=torch.long, device=depth.device)
        return self._score(*self._prepare(color, depth), index, rotations, depth.shape[-1])

    def _prepare(self, color: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per input image, once: colour relative to the table's (or black), at the trunk's scale,
        padded to the diagonal -> (maps (B, 4, P, P), background (B, 3, 1, 1))."""
        if depth.shape[-2] != depth.shape[-1]:
            raise ValueError(f"heightmaps must be square, got {depth.shape[-2]}x{depth.shape[-1]}")
        stride, scale = self.trunk.stride, self.trunk.input_scale
        background = table_colour(color) if self.border != "zeros" else torch.zeros_like(color[:, :, :1, :1])
        maps = torch.cat([color - background, depth], 1)  # the border's colour is 0 from here on
        if scale != 1.0:
            maps = F.avg_pool2d(maps, round(1 / scale))
        scaled = maps.shape[-1]
        padded = stride * math.ceil(scaled * math.sqrt(2) / stride)
        pad = (padded - scaled) // 2
        return F.pad(maps, (pad, padded - scaled - pad, pad, padded - scaled - pad)), background

    def _score(self, maps: torch.Tensor, background: torch.Tensor, images: torch.Tensor,
               rotations: Sequence[int], size: int) -> torch.Tensor:
        """Prepared image images[i] rotated to bin rotations[i], scored, rotated back, cropped to
        the heightmap -> (N, size, size)."""
        maps, background = maps[images], background[images]
        angles = torch.tensor([2 * math.pi * k / self.num_rotations for k in rotations],
                              dtype=maps.dtype, device=maps.device)
        maps = rotate_maps(maps, angles)
        color_n = (maps[:, :3] + background - self.color_mean) / self.color_std
        depth_n = (maps[:, 3:] - DEPTH_MEAN) / DEPTH_STD
        if self.channels_last:
            color_n = color_n.contiguous(memory_format=torch.channels_last)
            depth_n = depth_n.contiguous(memory_format=torch.channels_last)
        q = self.trunk(color_n, depth_n).float()
        q = rotate_maps(q, -angles)
        scale, padded = self.trunk.input_scale, maps.shape[-1]
        full = round(padded / scale)
        q = F.interpolate(q, size=(full, full), mode="bilinear", align_corners=False)
        crop = round((padded - round(size * scale)) // 2 / scale)
        return q[:, 0, crop:crop + size, crop:crop + size]


class PushGraspNet(nn.Module):
    """The two Q-networks of the policy, one per primitive."""

    def __init__(self, backbone: str = "fast", num_rotations: int = NUM_ROTATIONS,
                 trunk_weights: Path | None = None, border: str = "zeros") -> None:
        super().__init__()
        self.backbone = backbone
        self.num_rotations = num_rotations
        self.nets = nn.ModuleDict({kind: QNetwork(backbone, num_rotations, trunk_weights, border)
                                   for kind in PRIMITIVES})

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> dict[str, torch.Tensor]:
        return {kind: net(color, depth) for kind, net in self.nets.items()}
