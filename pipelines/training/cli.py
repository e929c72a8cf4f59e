"""`train`: fit the Laplacian network to `datagen supervise` shards (`train laplacian`, or
`train` with no subcommand) or the image reconstructor to `datagen render` shards
(`train recon`; see `train recon --help`) or the Delaunay carving classifier to `datagen
supervise` shards (`train carving`); `train curve RUN ...` plots runs' curves.

Examples
--------
  train --shards DATA/supervision --out runs/small --config small --device cpu
  train laplacian --shards DATA/supervision --out runs/small --resume
  train recon --shards DATA/render --out runs/recon --config cpu --threads 1
  train carving --shards DATA/supervision --out runs/carving
  train curve runs/small runs/recon --out curves.png --metrics loss
  torchrun --nproc_per_node 4 -m pipelines.training.cli --shards DATA/supervision \\
      --out runs/paper --device cuda --workers 4
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence

from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.laplacian.network import ModelConfig
from pipelines.trainer.command import (
    Trainer,
    run_trainer,
    start_configs,
    trainer_parser,
    with_flags,
)
from pipelines.trainer.control import TrainSummary
from pipelines.trainer.run_options import RunOptions
from pipelines.training.config import TrainConfig
from pipelines.training.loop import train
from pipelines.training.presets import PRESETS
from schemas.options import option_values
from schemas.storage import location

RECON, LAPLACIAN, CARVING, CURVE = "recon", "laplacian", "carving", "curve"
LAPLACIAN_TRAINER = Trainer(
    prog="train", description=__doc__ or "",
    shards_help="DATA/supervision folders written by `datagen supervise` (paths, or URIs "
    "that pyarrow.fs reads, such as s3://bucket/DATA/supervision); several train on their mix",
    shards_type=location, shards_nargs="+",
    presets=PRESETS, model_config=ModelConfig, train_config=TrainConfig,
    load_checkpoint=load_checkpoint)


def build_parser(prog: str = "train") -> argparse.ArgumentParser:
    """The Laplacian trainer's command line."""
    return trainer_parser(dataclasses.replace(LAPLACIAN_TRAINER, prog=prog))


def resolve_configs(args: argparse.Namespace) -> tuple[ModelConfig, TrainConfig]:
    """Preset (or, on --resume without --config, the run's own configs) plus the flags given;
    --channels without --blocks means one block per level."""
    model, fit = start_configs(LAPLACIAN_TRAINER, args)
    model_over = option_values(args, ModelConfig)
    blocks = {"blocks": (1,) * len(model_over["channels"])} \
        if "channels" in model_over and "blocks" not in model_over else {}
    return with_flags(model, args, **blocks), with_flags(fit, args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `train` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == [RECON]:
        from pipelines.reconstruction.train_cli import recon_main

        return recon_main(argv[1:])
    if argv[:1] == [CARVING]:
        from pipelines.carving.train_cli import carving_main

        return carving_main(argv[1:])
    if argv[:1] == [CURVE]:
        from pipelines.trainer.curves import curve_main

        return curve_main(argv[1:])
    if argv[:1] == [LAPLACIAN]:
        return laplacian_main(argv[1:], prog=f"train {LAPLACIAN}")
    return laplacian_main(argv)


def _describe(summary: TrainSummary) -> str:
    val = summary.val.get("loss")
    shown = f"val loss {val:.4f}, " if val is not None else ""
    return f"{shown}best {summary.progress.best_val:.4f}; "


def laplacian_main(argv: Sequence[str], prog: str = "train") -> int:
    """`train laplacian` (and `train` without a subcommand); returns the exit status."""
    trainer = dataclasses.replace(LAPLACIAN_TRAINER, prog=prog)
    args = trainer_parser(trainer).parse_args(argv)

    def fit(options: RunOptions) -> TrainSummary:
        return train(args.shards, args.out, *resolve_configs(args), options)

    return run_trainer(trainer, args, fit, _describe)


if __name__ == "__main__":
    sys.exit(main())
