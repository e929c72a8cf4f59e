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
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from pipelines.reconstruction.checkpoints import load_recon_checkpoint
from pipelines.reconstruction.config import (
    RECON_PRESETS,
    ReconModelConfig,
    ReconTrainConfig,
    recon_preset,
)
from pipelines.reconstruction.loop import train_recon
from pipelines.training.config import RunOptions
from schemas.options import OPTION_KEY, add_options, option_values

# RunOptions' flags that mean something here (the sampling-plan switch is the Laplacian's).
RUN_SPECS = {f.name: f.metadata[OPTION_KEY] for f in dataclasses.fields(RunOptions)
             if OPTION_KEY in f.metadata and f.name != "plan_in_workers"}


def build_recon_parser() -> argparse.ArgumentParser:
    """The `train recon` command line: model and training flags override the preset only when
    given."""
    parser = argparse.ArgumentParser(prog="train recon", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shards", type=Path, required=True,
                        help="DATA/render folder written by `datagen render`")
    parser.add_argument("--out", type=Path, required=True,
                        help="run folder: checkpoints last.pt/best.pt, metrics.csv")
    parser.add_argument("--config", choices=sorted(RECON_PRESETS),
                        help="preset to start from (default: paper; on --resume: the run's own)")
    add_options(parser.add_argument_group("model (overrides the preset)"), ReconModelConfig,
                override=True)
    add_options(parser.add_argument_group("training (overrides the preset)"), ReconTrainConfig,
                override=True)
    run = parser.add_argument_group("execution (does not change the result)")
    add_options(run, RunOptions, specs=RUN_SPECS)
    run.add_argument("--threads", type=int, help="CPU threads for torch (default: torch's)")
    return parser


def resolve_recon_configs(args: argparse.Namespace) -> tuple[ReconModelConfig, ReconTrainConfig]:
    """The preset (or, on --resume without --config, the run's own configs) plus the flags
    given."""
    if args.resume and args.config is None:
        state = load_recon_checkpoint(args.out / "last.pt")
        model = ReconModelConfig.from_dict(json.loads(state["model_config"]))
        fit = ReconTrainConfig.from_dict(json.loads(state["train_config"]))
    else:
        model, fit = recon_preset(args.config or "paper")
    return (dataclasses.replace(model, **option_values(args, ReconModelConfig)),
            dataclasses.replace(fit, **option_values(args, ReconTrainConfig)))


def recon_main(argv: Sequence[str]) -> int:
    """`train recon`; returns the exit status."""
    args = build_recon_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    run = option_values(args, RunOptions, specs=RUN_SPECS)
    options = RunOptions(**{**run, "log_every": max(1, run["log_every"])})
    try:
        model_config, train_config = resolve_recon_configs(args)
        summary = train_recon(args.shards, args.out, model_config, train_config, options)
    except ValueError as exc:
        print(f"train recon: error: {exc}", file=sys.stderr)
        return 2
    step = summary.progress.global_step
    if summary.stopped_early and (args.max_steps is None or step < args.max_steps):
        print(f"train recon: stopped at step {step}; continue with --resume", file=sys.stderr)
        return 130
    val = summary.val.get("loss")
    shown = f"val loss {val:.4f}, IoU {summary.val['iou']:.3f}, " if val is not None else ""
    print(f"train recon: {step} steps, {summary.progress.epoch} epochs, {shown}"
          f"checkpoints in {args.out}")
    return 0
