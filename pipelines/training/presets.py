"""Named model and training presets for `train --config`.

- "paper": the network of the paper and its public code (Point Transformer levels of width
  64, 64, 128, 256, 512 with k = 16 and a quarter of the points kept per level, 64-d point
  features, head MLPs 128-256-1 with batch norm, LeakyReLU 0.2 and dropout 0.5) trained as in
  the supplementary (batch 8, polynomial learning-rate decay) on every KNN pair of every shape.
- "small": a narrower, shallower encoder (32-d point features), smaller heads and the pairs
  of 512 random points per shape per step, sized to train a useful model on a 2-core CPU
  within about an hour.
- "benchmark": "small" with the training recipe of the benchmark (README "Reproducing the
  benchmark"): a fresh random subset of 2048 points per shape and step with its KNN pairs and
  labels recomputed, rotation about the up axis and 10% scale jitter, 40 epochs.
"""

from __future__ import annotations

from dataclasses import replace

from pipelines.laplacian.network import ModelConfig
from pipelines.training.config import TrainConfig

SMALL_MODEL = ModelConfig(channels=(32, 32, 64, 128), blocks=(1, 1, 1, 1), share=4,
                          head_widths=(64, 128), dropout=0.1)
SMALL_TRAINING = TrainConfig(epochs=100, batch_size=4, lr=2e-3, pair_rows=512)

PRESETS: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "paper": (ModelConfig(), TrainConfig()),
    "small": (SMALL_MODEL, SMALL_TRAINING),
    "benchmark": (SMALL_MODEL, replace(SMALL_TRAINING, epochs=40, point_subset=2048,
                                       rotate_up=True, scale_jitter=0.1)),
}


def preset(name: str) -> tuple[ModelConfig, TrainConfig]:
    """The (model, training) configs of a named preset."""
    if name not in PRESETS:
        raise ValueError(f"unknown config {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]
