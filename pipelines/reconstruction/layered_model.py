"""The layered-depth reconstructor: a U-Net from the cropped image to K peeled depth layers.

The input is the reconstructor's usual crop (RGB premultiplied by coverage, plus coverage;
`pipelines.reconstruction.data.network_input`); the output, at `output_size`, is per pixel and
layer a depth in the crop's normalized frame (`pipelines.reconstruction.crop.to_ndc`), a hit
logit and an sRGB albedo. Depths are ordered by construction: layer 1 is free and every later
layer adds a positive (softplus) increment, so an exit never lies in front of its entry.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional

from pipelines.reconstruction.config import LayeredModelConfig

IN_CHANNELS = 4


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    return nn.GroupNorm(min(8, channels // 4) or 1, channels)


class ConvPair(nn.Module):
    """Two 3x3 convolutions with normalization ("group" or "batch") and ReLU, the first with
    the given stride."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1, norm: str = "group") -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False),
            _norm(norm, c_out), nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), _norm(norm, c_out),
            nn.ReLU(inplace=True))

    def forward(self, x: Tensor) -> Tensor:
        return self.body(x)


@dataclass
class Layers:
    """Network output for a batch: depth (B, K, S, S) in the normalized frame, hit logits
    (B, K, S, S) and albedo (B, K, 3, S, S) in [0, 1]."""

    depth: Tensor
    hit_logits: Tensor
    albedo: Tensor


class LayeredModel(nn.Module):
    """U-Net with skip connections; `widths[0]` is the width at the output resolution."""

    def __init__(self, config: LayeredModelConfig) -> None:
        super().__init__()
        self.config = config
        widths = config.widths
        # Strides from the input to the output resolution, then halvings below it.
        reduce = config.image_size // config.output_size
        norm = config.norm
        self.stem = ConvPair(IN_CHANNELS, widths[0], stride=reduce, norm=norm)
        self.down = nn.ModuleList(ConvPair(widths[i], widths[i + 1], stride=2, norm=norm)
                                  for i in range(len(widths) - 1))
        self.up = nn.ModuleList(ConvPair(widths[i + 1] + widths[i], widths[i], norm=norm)
                                for i in range(len(widths) - 1))
        self.head = nn.Conv2d(widths[0], 5 * config.layers, 1)

    def forward(self, images: Tensor) -> Layers:
        """Layers of a batch of network inputs (B, 4, image_size, image_size)."""
        skips = [self.stem(images)]
        for down in self.down:
            skips.append(down(skips[-1]))
        x = skips.pop()
        for up in reversed(self.up):
            skip = skips.pop()
            x = functional.interpolate(x, size=skip.shape[-2:], mode="bilinear",
                                       align_corners=False)
            x = up(torch.cat([x, skip], dim=1))
        k = self.config.layers
        out = self.head(x)
        first, steps = out[:, :1], functional.softplus(out[:, 1:k])
        depth = torch.cat([first, first + torch.cumsum(steps, dim=1)], dim=1)
        batch, _, height, width = out.shape
        albedo = torch.sigmoid(out[:, 2 * k:].reshape(batch, k, 3, height, width))
        return Layers(depth, out[:, k:2 * k], albedo)
