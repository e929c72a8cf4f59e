"""The pixel-aligned implicit function (PIFu) with Tex-PIFu's texture branch, in plain PyTorch.

An image filter (stacked hourglasses of PIFu's ConvBlocks, group norm) turns the cropped image
(RGB premultiplied by the mask, plus the mask) into feature maps at a quarter of its
resolution. A query point in the crop's normalized frame (`pipelines.reconstruction.crop.to_ndc`)
reads the maps at its (x, y) with `grid_sample` (bilinear, align_corners=False), appends its
depth z, and an MLP maps that to an occupancy logit. The texture branch has its own filter; its
MLP reads [texture feature, shape feature, z] with the shape feature detached, so texture
training never moves the shape network (Tex-PIFu trains colour with the shape encoder frozen).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional

from pipelines.reconstruction.config import ReconModelConfig

IN_CHANNELS = 4


def _norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(32, channels // 4) or 1, channels)


class ConvBlock(nn.Module):
    """PIFu's ConvBlock: three pre-activated 3x3 convolutions of widths out/2, out/4 and out/4
    whose outputs are concatenated, plus a (1x1 when the width changes) skip."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        if c_out % 4:
            raise ValueError(f"block widths must be multiples of 4, not {c_out}")
        widths = [c_in, c_out // 2, c_out // 4, c_out // 4]
        self.convs = nn.ModuleList(
            nn.Sequential(_norm(widths[i]), nn.ReLU(),
                          nn.Conv2d(widths[i], widths[i + 1], 3, padding=1, bias=False))
            for i in range(3))
        self.skip = nn.Identity() if c_in == c_out else nn.Sequential(
            _norm(c_in), nn.ReLU(), nn.Conv2d(c_in, c_out, 1, bias=False))

    def forward(self, x: Tensor) -> Tensor:
        outputs, hidden = [], x
        for conv in self.convs:
            hidden = conv(hidden)
            outputs.append(hidden)
        return self.skip(x) + torch.cat(outputs, dim=1)


class Hourglass(nn.Module):
    """Newell et al.'s hourglass: a residual branch at this resolution plus a pooled branch
    that recurses `depth - 1` times and is upsampled back."""

    def __init__(self, depth: int, channels: int) -> None:
        super().__init__()
        self.up = ConvBlock(channels, channels)
        self.down = ConvBlock(channels, channels)
        self.inner = Hourglass(depth - 1, channels) if depth > 1 else ConvBlock(channels,
                                                                                    channels)
        self.out = ConvBlock(channels, channels)

    def forward(self, x: Tensor) -> Tensor:
        low = self.out(self.inner(self.down(functional.avg_pool2d(x, 2))))
        return self.up(x) + functional.interpolate(low, scale_factor=2.0, mode="bilinear",
                                          align_corners=False)


class HourglassFilter(nn.Module):
    """PIFu's image filter: stem to 1/4 resolution, then stacked hourglasses whose outputs feed
    the next stack; returns one feature map per stack."""

    def __init__(self, stem: int, channels: int, stacks: int, depth: int, out: int) -> None:
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(IN_CHANNELS, stem, 7, stride=2, padding=3),
                                  _norm(stem), nn.ReLU(), ConvBlock(stem, channels),
                                  nn.AvgPool2d(2), ConvBlock(channels, channels))
        self.hourglasses = nn.ModuleList(Hourglass(depth, channels) for _ in range(stacks))
        self.heads = nn.ModuleList(nn.Sequential(ConvBlock(channels, channels),
                                                 nn.Conv2d(channels, channels, 1),
                                                 _norm(channels), nn.ReLU())
                                   for _ in range(stacks))
        self.outputs = nn.ModuleList(nn.Conv2d(channels, out, 1) for _ in range(stacks))
        self.merges = nn.ModuleList(nn.Conv2d(channels + out, channels, 1)
                                    for _ in range(stacks - 1))

    def forward(self, image: Tensor) -> list[Tensor]:
        x = self.stem(image)
        maps = []
        for i, (hourglass, head, output) in enumerate(zip(self.hourglasses, self.heads,
                                                          self.outputs, strict=True)):
            hidden = head(hourglass(x))
            feature = output(hidden)
            maps.append(feature)
            if i < len(self.merges):
                x = x + self.merges[i](torch.cat([hidden, feature], dim=1))
        return maps


class PointMLP(nn.Module):
    """PIFu's surface classifier: Linear + LeakyReLU layers with the input concatenated to
    every hidden layer after the first."""

    def __init__(self, c_in: int, widths: tuple[int, ...], c_out: int) -> None:
        super().__init__()
        sizes = [c_in, *widths]
        self.layers = nn.ModuleList(
            nn.Linear(sizes[i] + (c_in if i > 0 else 0), sizes[i + 1]) for i in range(len(widths)))
        self.last = nn.Linear(sizes[-1] + (c_in if widths else 0), c_out)

    def forward(self, x: Tensor) -> Tensor:
        hidden = x
        for i, layer in enumerate(self.layers):
            hidden = functional.leaky_relu(layer(hidden if i == 0 else torch.cat([hidden, x], -1)))
        return self.last(torch.cat([hidden, x], -1) if self.layers else hidden)


def sample_features(feature_map: Tensor, ndc: Tensor) -> Tensor:
    """Bilinear features (B, N, C) of a map (B, C, h, w) at points (B, N, >=2) whose x, y are
    normalized image coordinates; zero outside the image."""
    grid = ndc[:, :, None, :2]
    sampled = functional.grid_sample(feature_map, grid, mode="bilinear", padding_mode="zeros",
                            align_corners=False)
    return sampled[..., 0].transpose(1, 2)


@dataclass
class ImageFeatures:
    """The filters' outputs for a batch of images: one shape map per stack, one texture map."""

    shape: list[Tensor]
    texture: Tensor


class ReconModel(nn.Module):
    """PIFu occupancy plus Tex-PIFu colour (see the module docstring)."""

    def __init__(self, config: ReconModelConfig) -> None:
        super().__init__()
        self.config = config
        self.shape_filter = HourglassFilter(config.stem_channels, config.channels, config.stacks,
                                            config.depth, config.feature_dim)
        self.occupancy_mlp = PointMLP(config.feature_dim + 1, config.mlp_widths, 1)
        self.texture_filter = HourglassFilter(config.stem_channels, config.texture_channels,
                                              config.texture_stacks, config.depth,
                                              config.texture_feature_dim)
        self.texture_mlp = PointMLP(config.texture_feature_dim + config.feature_dim + 1,
                                    config.texture_mlp_widths, 3)

    def encode(self, images: Tensor) -> ImageFeatures:
        """Feature maps of images (B, 4, S, S)."""
        return ImageFeatures(self.shape_filter(images), self.texture_filter(images)[-1])

    def occupancy_logits(self, features: ImageFeatures, ndc: Tensor) -> Tensor:
        """Occupancy logits (stacks, B, N) at normalized points (B, N, 3), one per stack."""
        z = ndc[..., 2:3]
        return torch.stack([self.occupancy_mlp(torch.cat([sample_features(m, ndc), z], -1))[..., 0]
                            for m in features.shape])

    def colours(self, features: ImageFeatures, ndc: Tensor) -> Tensor:
        """RGB in [0, 1] (B, N, 3) at normalized points (B, N, 3); no gradient reaches the
        shape filter."""
        shape = sample_features(features.shape[-1].detach(), ndc)
        texture = sample_features(features.texture, ndc)
        return torch.sigmoid(self.texture_mlp(torch.cat([texture, shape, ndc[..., 2:3]], -1)))
