"""What a training run is configured with: `TrainConfig` (what it learns, stored in every
checkpoint) and the optimizer and schedule a config names (how a run executes is
`pipelines.trainer.run_options.RunOptions`).

The fields that `train` exposes carry their flag in `option(...)` metadata (see
`schemas.options`); the command line is built from them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import torch
from torch import nn

from pipelines.laplacian.losses import LOSS_KINDS
from schemas.options import option

OPTIMIZERS = ("adam", "adamw", "sgd")
SCHEDULES = ("poly", "cosine", "constant")


def point_count(text: str) -> int | None:
    """A point count from the command line, where 0 means all points (None)."""
    count = int(text)
    return None if count == 0 else count


@dataclass(frozen=True)
class TrainConfig:
    """Everything besides the architecture that changes what a run learns (stored in every
    checkpoint; a resumed run must match it).

    Attributes
    ----------
    epochs, batch_size
        Passes over the train split; shapes per batch and rank.
    optimizer, lr, weight_decay, momentum
        One of OPTIMIZERS with its settings (momentum is SGD's).
    schedule, poly_power
        Learning-rate decay over all steps: one of SCHEDULES ("poly" is
        lr * (1 - step / steps) ** poly_power).
    loss, lambda_w, lambda_m, lambda_action, row_relative
        See `pipelines.laplacian.losses.LossWeights`.
    pair_sampling
        "knn" (KPS) or "uniform" (the "no KPS" ablation).
    pair_rows
        Points per shape whose pairs enter each step's loss (None: all points).
    shuffle_buffer
        Rows in the streaming shuffle buffer.
    point_subset, density_jitter, rotate_up, scale_jitter
        Training-time augmentation (see `pipelines.data.augment.Augmentation`); validation
        always sees the stored clouds as they are.
    grad_clip
        Maximum gradient norm (0: no clipping).
    ema_decay
        Per-step decay of an exponential moving average of the weights, written as `ema.pt`
        beside `last.pt` (0: none). On the issue-21 fine-tune it was no better than the end
        of a schedule that decays to zero (results/families/README.md, "Session 10").
    seed
        Seeds initialization, dropout and the data order.
    init
        A Laplacian checkpoint whose weights a new run starts from (fine-tuning: a fresh
        optimizer and schedule; the same model config).
    """

    epochs: int = field(default=100, metadata=option("passes over the train split"))
    batch_size: int = field(default=8, metadata=option("shapes per batch and rank"))
    optimizer: str = field(default="adam", metadata=option("default: adam", choices=OPTIMIZERS))
    lr: float = field(default=1e-3, metadata=option("initial learning rate"))
    weight_decay: float = field(default=0.0,
                                metadata=option("L2 penalty (decoupled for adamw)"))
    momentum: float = field(default=0.9, metadata=option("SGD momentum"))
    schedule: str = field(default="poly", metadata=option("learning-rate decay over the run",
                                                          choices=SCHEDULES))
    poly_power: float = field(default=0.9, metadata=option("exponent of the polynomial decay"))
    loss: str = field(default="l1", metadata=option("l1 (paper Eq. 6) or mse (public code)",
                                                    choices=LOSS_KINDS))
    lambda_w: float = field(default=100.0, metadata=option("weight of the W term (paper: 100)"))
    lambda_m: float = field(default=1.0, metadata=option("weight of the M^-1 term (paper: 1)"))
    lambda_action: float = field(default=0.0, metadata=option(
        "weight of a loss on L's action on smooth probe functions (NeLo-style; 0: off)"))
    row_relative: bool = field(default=False, metadata=option(
        "measure the L term relative to each point's row scale, so that fine parts weigh as "
        "much as coarse ones"))
    pair_sampling: str = field(default="knn", metadata=option(
        "ablation: pairs drawn uniformly instead of KNN pairs", flag="--no-kps",
        const="uniform"))
    pair_rows: int | None = field(default=None, metadata=option(
        "points per shape whose pairs enter each step (0: all)", parse=point_count))
    shuffle_buffer: int = field(default=32, metadata=option("rows in the shuffle buffer"))
    point_subset: int | None = field(default=None, metadata=option(
        "points per shape drawn at random each step, KNN pairs and labels recomputed from the "
        "stored full L (0: the stored cloud)", parse=point_count))
    density_jitter: float = field(default=0.0, metadata=option(
        "augment: point subsets of a random size in [(1 - s) n, n] whose density grows "
        "exp(4 s)-fold along a random direction (needs --point-subset)"))
    rotate_up: bool = field(default=False, metadata=option(
        "augment: rotate each shape by a random angle about the z (up) axis"))
    scale_jitter: float = field(default=0.0, metadata=option(
        "augment: scale each shape by a random factor in [1 - s, 1 + s]"))
    grad_clip: float = field(default=0.0, metadata=option("max gradient norm (0: off)"))
    ema_decay: float = field(default=0.0, metadata=option(
        "also keep a moving average of the weights with this decay per step, written as "
        "ema.pt beside last.pt (e.g. 0.99; 0: off)"))
    seed: int = field(default=0, metadata=option("seed of initialization, dropout, data order"))
    init: str = field(default="", metadata=option(
        "start from this Laplacian checkpoint's weights (fine-tuning; same model config)"))

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be at least 1")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")

    def to_json(self) -> str:
        """The config as a JSON string (what checkpoints store)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """Rebuild from a dict of field values."""
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown train config fields: {sorted(unknown)}")
        return cls(**values)


def build_optimizer(model: nn.Module, config: TrainConfig) -> torch.optim.Optimizer:
    """The configured optimizer over all parameters."""
    params = model.parameters()
    if config.optimizer == "adam":
        return torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    if config.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum,
                           weight_decay=config.weight_decay)


def build_schedule(optimizer: torch.optim.Optimizer, config: TrainConfig,
                   total_steps: int) -> torch.optim.lr_scheduler.LRScheduler:
    """Per-step learning-rate decay over the whole run."""
    sched = torch.optim.lr_scheduler
    if config.schedule == "poly":
        return sched.PolynomialLR(optimizer, total_iters=total_steps, power=config.poly_power)
    if config.schedule == "cosine":
        return sched.CosineAnnealingLR(optimizer, T_max=total_steps)
    return sched.ConstantLR(optimizer, factor=1.0, total_iters=0)
