"""`train recon`: fit the pixel-aligned reconstructor to `datagen render` shards.

Renders for it are best made with `datagen render --projection orthographic` (the camera it
is used with); the samples come from the sibling `recon_samples` folder of --shards.

Examples
--------
  train recon --shards DATA/render --out runs/recon --config cpu --threads 1
  train recon --shards DATA/render --out runs/recon --resume
  train recon --shards DATA/render --out runs/recon-paper --config paper --device cuda
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path

from pipelines.reconstruction.checkpoints import load_recon_checkpoint
from pipelines.reconstruction.config import RECON_PRESETS, ReconModelConfig, ReconTrainConfig
from pipelines.reconstruction.loop import train_recon
from pipelines.training.command import (
    Trainer,
    run_trainer,
    start_configs,
    trainer_parser,
    with_flags,
)
from pipelines.training.config import RunOptions
from pipelines.training.control import TrainSummary
from schemas.options import OPTION_KEY

RECON_TRAINER = Trainer(
    prog="train recon", description=__doc__ or "",
    shards_help="DATA/render folder written by `datagen render`", shards_type=Path,
    presets=RECON_PRESETS, model_config=ReconModelConfig, train_config=ReconTrainConfig,
    load_checkpoint=load_recon_checkpoint,
    # RunOptions' flags that mean something here (the sampling-plan switch is the Laplacian's).
    run_specs={f.name: f.metadata[OPTION_KEY] for f in dataclasses.fields(RunOptions)
               if OPTION_KEY in f.metadata and f.name != "plan_in_workers"})


def build_recon_parser() -> argparse.ArgumentParser:
    """The `train recon` command line."""
    return trainer_parser(RECON_TRAINER)


def resolve_recon_configs(args: argparse.Namespace) -> tuple[ReconModelConfig, ReconTrainConfig]:
    """The preset (or, on --resume without --config, the run's own configs) plus the flags
    given."""
    model, fit = start_configs(RECON_TRAINER, args)
    return with_flags(model, args), with_flags(fit, args)


def _describe(summary: TrainSummary) -> str:
    val = summary.val.get("loss")
    return f"val loss {val:.4f}, IoU {summary.val['iou']:.3f}, " if val is not None else ""


def recon_main(argv: Sequence[str]) -> int:
    """`train recon`; returns the exit status."""
    args = build_recon_parser().parse_args(argv)

    def fit(options: RunOptions) -> TrainSummary:
        return train_recon(args.shards, args.out, *resolve_recon_configs(args), options)

    return run_trainer(RECON_TRAINER, args, fit, _describe)
