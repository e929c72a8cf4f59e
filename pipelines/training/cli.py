"""`train`: fit the Laplacian network to `datagen supervise` shards (`train laplacian`, or
`train` with no subcommand) or the image reconstructor to `datagen render` shards
(`train recon`; see `train recon --help`).

Examples
--------
  train --shards DATA/supervision --out runs/small --config small --device cpu
  train laplacian --shards DATA/supervision --out runs/small --resume
  train recon --shards DATA/render --out runs/recon --config cpu --threads 1
  torchrun --nproc_per_node 4 -m pipelines.training.cli --shards DATA/supervision \\
      --out runs/paper --device cuda --workers 4
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.laplacian.network import ModelConfig
from pipelines.training.config import RunOptions, TrainConfig
from pipelines.training.loop import train
from pipelines.training.presets import PRESETS, preset
from schemas.options import add_options, option_values
from schemas.storage import location

RECON, LAPLACIAN = "recon", "laplacian"


def build_parser(prog: str = "train") -> argparse.ArgumentParser:
    """The Laplacian trainer's command line: model and training flags come from the option
    fields of ModelConfig and TrainConfig (and override the preset only when given), execution
    flags from RunOptions."""
    parser = argparse.ArgumentParser(
        prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--shards", type=location, required=True,
                        help="DATA/supervision folder written by `datagen supervise` (a path, "
                        "or a URI that pyarrow.fs reads, such as s3://bucket/DATA/supervision)")
    parser.add_argument("--out", type=Path, required=True,
                        help="run folder: checkpoints last.pt/best.pt, metrics.csv")
    parser.add_argument("--config", choices=sorted(PRESETS),
                        help="preset to start from (default: paper; on --resume: the run's own)")
    add_options(parser.add_argument_group("model (overrides the preset)"), ModelConfig,
                override=True)
    add_options(parser.add_argument_group("training (overrides the preset)"), TrainConfig,
                override=True)
    run = parser.add_argument_group("execution (does not change the result)")
    add_options(run, RunOptions)
    run.add_argument("--threads", type=int, help="CPU threads for torch (default: torch's)")
    return parser


def resolve_configs(args: argparse.Namespace) -> tuple[ModelConfig, TrainConfig]:
    """Preset (or, on --resume without --config, the run's own configs) plus the flags given;
    --channels without --blocks means one block per level."""
    if args.resume and args.config is None:
        state = load_checkpoint(args.out / "last.pt")
        model = ModelConfig.from_dict(json.loads(state["model_config"]))
        fit = TrainConfig.from_dict(json.loads(state["train_config"]))
    else:
        model, fit = preset(args.config or "paper")
    model_over = option_values(args, ModelConfig)
    if "channels" in model_over and "blocks" not in model_over:
        model_over["blocks"] = (1,) * len(model_over["channels"])
    fit_over = option_values(args, TrainConfig)
    return dataclasses.replace(model, **model_over), dataclasses.replace(fit, **fit_over)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `train` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == [RECON]:
        from pipelines.training.recon_cli import recon_main

        return recon_main(argv[1:])
    if argv[:1] == [LAPLACIAN]:
        return laplacian_main(argv[1:], prog=f"train {LAPLACIAN}")
    return laplacian_main(argv)


def laplacian_main(argv: Sequence[str], prog: str = "train") -> int:
    """`train laplacian` (and `train` without a subcommand); returns the exit status."""
    args = build_parser(prog).parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    run = option_values(args, RunOptions)
    options = RunOptions(**{**run, "log_every": max(1, run["log_every"])})
    try:
        model_config, train_config = resolve_configs(args)
        summary = train(args.shards, args.out, model_config, train_config, options)
    except ValueError as exc:
        print(f"train: error: {exc}", file=sys.stderr)
        return 2
    if int(os.environ.get("RANK", "0")) != 0:
        return 0
    step = summary.progress.global_step
    if summary.stopped_early and (args.max_steps is None or step < args.max_steps):
        print(f"train: stopped at step {step}; continue with --resume", file=sys.stderr)
        return 130
    val = summary.val.get("loss")
    shown = f"val loss {val:.4f}, " if val is not None else ""
    print(f"train: {step} steps, {summary.progress.epoch} epochs, {shown}"
          f"best {summary.progress.best_val:.4f}; checkpoints in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
