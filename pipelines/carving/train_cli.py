"""`train carving`: fit the carving classifier (which of the points' Delaunay tets lie inside)
to `datagen supervise` shards; `popout evaluate --carving RUN/best.pt` then scores the
cotangent Laplacian of the tets it keeps.

The train and val rows of every --shards folder give the examples, built once (about 1 s a
row) into OUT/examples/ and reused on --resume.

Examples
--------
  train carving --shards DATA/supervision CREATURES/supervision --out runs/carving
  train carving --shards DATA/supervision --out runs/carving --resume
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from pipelines.carving.classifier import load_carving_checkpoint
from pipelines.carving.config import CARVING_PRESETS, CarvingModelConfig, CarvingTrainConfig
from pipelines.carving.loop import train_carving
from pipelines.trainer.command import (
    Trainer,
    run_trainer,
    start_configs,
    trainer_parser,
    with_flags,
)
from pipelines.trainer.control import TrainSummary
from pipelines.trainer.run_options import RunOptions, run_specs_without

# RunOptions' flags that mean something here (the examples sit in memory: no loader workers).
_RUN_SPECS = run_specs_without("plan_in_workers", "workers", "device")
CARVING_TRAINER = Trainer(
    prog="train carving", description=__doc__ or "",
    shards_help="DATA/supervision folders written by `datagen supervise`",
    shards_type=Path, shards_nargs="+", presets=CARVING_PRESETS,
    model_config=CarvingModelConfig, train_config=CarvingTrainConfig,
    load_checkpoint=load_carving_checkpoint, run_specs=_RUN_SPECS, default_preset="default")


def _describe(summary: TrainSummary) -> str:
    val = summary.val
    return (f"val loss {val['loss']:.4f}, accuracy {val['accuracy']:.4f}, "
            if "loss" in val else "")


def carving_main(argv: Sequence[str]) -> int:
    """`train carving`; returns the exit status."""
    args = trainer_parser(CARVING_TRAINER).parse_args(argv)

    def fit(options: RunOptions) -> TrainSummary:
        model, config = start_configs(CARVING_TRAINER, args)
        return train_carving(args.shards, args.out, with_flags(model, args),
                             with_flags(config, args), options)

    return run_trainer(CARVING_TRAINER, args, fit, _describe)
