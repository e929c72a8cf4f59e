"""What a training run is configured with: `TrainConfig` (what it learns, stored in every
checkpoint), `RunOptions` (how it executes), and the optimizer and schedule a config names.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
from torch import nn

OPTIMIZERS = ("adam", "adamw", "sgd")
SCHEDULES = ("poly", "cosine", "constant")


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
    loss, lambda_w, lambda_m
        See `pipelines.laplacian.losses.LossWeights`.
    pair_sampling
        "knn" (KPS) or "uniform" (the "no KPS" ablation).
    pair_rows
        Points per shape whose pairs enter each step's loss (None: all points).
    shuffle_buffer
        Rows in the streaming shuffle buffer.
    grad_clip
        Maximum gradient norm (0: no clipping).
    seed
        Seeds initialization, dropout and the data order.
    """

    epochs: int = 100
    batch_size: int = 8
    optimizer: str = "adam"
    lr: float = 1e-3
    weight_decay: float = 0.0
    momentum: float = 0.9
    schedule: str = "poly"
    poly_power: float = 0.9
    loss: str = "l1"
    lambda_w: float = 100.0
    lambda_m: float = 1.0
    pair_sampling: str = "knn"
    pair_rows: int | None = None
    shuffle_buffer: int = 32
    grad_clip: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be at least 1")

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


@dataclass(frozen=True)
class RunOptions:
    """How a run executes, none of which changes what it learns.

    Attributes
    ----------
    device
        "cpu" or "cuda" (under torchrun each rank takes GPU LOCAL_RANK).
    workers
        DataLoader worker processes per rank.
    plan_in_workers
        With workers, compute the encoder's sampling plan (FPS, kNN) in them.
    resume
        Continue from `last.pt` of the run directory.
    max_steps
        Stop (saving `last.pt`) once this many steps are done in total.
    checkpoint_every, log_every
        Steps between `last.pt` writes (0: only at epoch ends) and between CSV train rows.
    progress
        Show a progress bar.
    deterministic
        Use PyTorch's deterministic kernels (some CPU scatter-adds race across threads
        otherwise); ops that have none only warn.
    """

    device: str = "cpu"
    workers: int = 0
    plan_in_workers: bool = True
    resume: bool = False
    max_steps: int | None = None
    checkpoint_every: int = 0
    log_every: int = 10
    progress: bool = True
    deterministic: bool = True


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
