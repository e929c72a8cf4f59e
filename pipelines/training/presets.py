"""Named model and training presets for `train --config`.

- "paper": the network of the paper and its public code (Point Transformer levels of width
  64, 64, 128, 256, 512 with k = 16 and a quarter of the points kept per level, 64-d point
  features, head MLPs 128-256-1 with batch norm, LeakyReLU 0.2 and dropout 0.5) trained as in
  the supplementary (batch 8, polynomial learning-rate decay) on every KNN pair of every shape.
- "small": a narrower, shallower encoder (32-d point features), smaller heads and the pairs
  of 512 random points per shape per step, sized to train a useful model on a 2-core CPU
  within about an hour.
"""

from __future__ import annotations

from pipelines.laplacian.network import ModelConfig
from pipelines.training.config import TrainConfig

PRESETS: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "paper": (ModelConfig(), TrainConfig()),
    "small": (
        ModelConfig(
            channels=(32, 32, 64, 128),
            blocks=(1, 1, 1, 1),
            share=4,
            head_widths=(64, 128),
            dropout=0.1,
        ),
        TrainConfig(epochs=100, batch_size=4, lr=2e-3, pair_rows=512),
    ),
}


def preset(name: str) -> tuple[ModelConfig, TrainConfig]:
    """The (model, training) configs of a named preset."""
    if name not in PRESETS:
        raise ValueError(f"unknown config {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]
