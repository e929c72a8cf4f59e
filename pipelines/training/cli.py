"""`train`: fit the Laplacian network to `datagen supervise` shards.

Examples
--------
  train --shards DATA/supervision --out runs/small --config small --device cpu
  train --shards DATA/supervision --out runs/small --resume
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
from typing import Any

import torch

from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.laplacian.losses import LOSS_KINDS
from pipelines.laplacian.network import PAIR_FEATURES, ModelConfig
from pipelines.training.config import OPTIMIZERS, SCHEDULES, RunOptions, TrainConfig
from pipelines.training.loop import train
from pipelines.training.presets import PRESETS, preset


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") \
            from exc


def build_parser() -> argparse.ArgumentParser:
    """The `train` command line."""
    parser = argparse.ArgumentParser(
        prog="train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--shards", type=Path, required=True,
                        help="DATA/supervision folder written by `datagen supervise`")
    parser.add_argument("--out", type=Path, required=True,
                        help="run folder: checkpoints last.pt/best.pt, metrics.csv")
    parser.add_argument("--config", choices=sorted(PRESETS),
                        help="preset to start from (default: paper; on --resume: the run's own)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out exactly where its last.pt left it")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                        help="where to train; under torchrun each rank takes GPU LOCAL_RANK")
    parser.add_argument("--seed", type=int, help="seed of initialization, dropout, data order")

    model = parser.add_argument_group("model (overrides the preset)")
    model.add_argument("--channels", type=_ints, help="encoder widths per level, e.g. 64,64,128")
    model.add_argument("--blocks", type=_ints, help="encoder blocks per level, e.g. 1,1,1")
    model.add_argument("--k-encoder", type=int, help="neighbours of attention and pooling")
    model.add_argument("--head-widths", type=_ints, help="hidden widths of the MLP heads")
    model.add_argument("--dropout", type=float, help="dropout of the MLP heads")
    model.add_argument("--pair-feature", choices=PAIR_FEATURES,
                       help="ad_em: |p_i - p_j| and f_i * f_j (paper); ablations em_only / "
                            "ad_only use element-wise product / absolute difference for both")
    model.add_argument("--no-alpha", action="store_true",
                       help="ablation: L_ij = phi(g) without the edge weight alpha")
    model.add_argument("--inv-mass-range", type=float, help="upper bound of predicted M^-1")
    model.add_argument("--k-pairs", type=int, help="KNN pairs per point (must match the shards)")

    fit = parser.add_argument_group("training (overrides the preset)")
    fit.add_argument("--epochs", type=int, help="passes over the train split")
    fit.add_argument("--batch-size", type=int, help="shapes per batch and rank")
    fit.add_argument("--optimizer", choices=OPTIMIZERS, help="default: adam")
    fit.add_argument("--lr", type=float, help="initial learning rate")
    fit.add_argument("--weight-decay", type=float,
                     help="L2 penalty (decoupled for adamw)")
    fit.add_argument("--momentum", type=float, help="SGD momentum")
    fit.add_argument("--schedule", choices=SCHEDULES, help="learning-rate decay over the run")
    fit.add_argument("--poly-power", type=float, help="exponent of the polynomial decay")
    fit.add_argument("--loss", choices=LOSS_KINDS, help="l1 (paper Eq. 6) or mse (public code)")
    fit.add_argument("--lambda-w", type=float, help="weight of the W term (paper: 100)")
    fit.add_argument("--lambda-m", type=float, help="weight of the M^-1 term (paper: 1)")
    fit.add_argument("--no-kps", action="store_true",
                     help="ablation: pairs drawn uniformly instead of KNN pairs")
    fit.add_argument("--pair-rows", type=int,
                     help="points per shape whose pairs enter each step (0: all)")
    fit.add_argument("--shuffle-buffer", type=int, help="rows in the shuffle buffer")
    fit.add_argument("--grad-clip", type=float, help="max gradient norm (0: off)")

    run = parser.add_argument_group("execution (does not change the result)")
    run.add_argument("--workers", type=int, default=0, help="data-loading processes per rank")
    run.add_argument("--no-plan-in-workers", action="store_true",
                     help="compute the encoder's FPS/kNN plan in the training process")
    run.add_argument("--max-steps", type=int, help="stop (saving last.pt) after this many steps")
    run.add_argument("--checkpoint-every", type=int, default=0,
                     help="steps between last.pt writes besides epoch ends (0: epoch ends)")
    run.add_argument("--log-every", type=int, default=10, help="steps between CSV train rows")
    run.add_argument("--threads", type=int, help="CPU threads for torch (default: torch's)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _overrides(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """Config fields the command line sets explicitly."""
    model = {
        "channels": args.channels,
        "blocks": args.blocks,
        "k_encoder": args.k_encoder,
        "head_widths": args.head_widths,
        "dropout": args.dropout,
        "pair_feature": args.pair_feature,
        "use_alpha": False if args.no_alpha else None,
        "inv_mass_range": args.inv_mass_range,
        "k_pairs": args.k_pairs,
    }
    fit = {
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "optimizer": args.optimizer,
        "lr": args.lr,
        "weight_decay": args.weight_decay,
        "momentum": args.momentum,
        "schedule": args.schedule,
        "poly_power": args.poly_power,
        "loss": args.loss,
        "lambda_w": args.lambda_w,
        "lambda_m": args.lambda_m,
        "pair_sampling": "uniform" if args.no_kps else None,
        "pair_rows": args.pair_rows,
        "shuffle_buffer": args.shuffle_buffer,
        "grad_clip": args.grad_clip,
        "seed": args.seed,
    }
    model = {k: v for k, v in model.items() if v is not None}
    fit = {k: v for k, v in fit.items() if v is not None}
    if fit.get("pair_rows") == 0:
        fit["pair_rows"] = None
    if args.channels is not None and args.blocks is None:
        model["blocks"] = (1,) * len(args.channels)
    return model, fit


def resolve_configs(args: argparse.Namespace) -> tuple[ModelConfig, TrainConfig]:
    """Preset (or, on --resume without --config, the run's own configs) plus overrides."""
    if args.resume and args.config is None:
        state = load_checkpoint(args.out / "last.pt")
        model = ModelConfig.from_dict(json.loads(state["model_config"]))
        fit = TrainConfig.from_dict(json.loads(state["train_config"]))
    else:
        model, fit = preset(args.config or "paper")
    model_over, fit_over = _overrides(args)
    return dataclasses.replace(model, **model_over), dataclasses.replace(fit, **fit_over)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `train` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    options = RunOptions(
        device=args.device,
        workers=args.workers,
        plan_in_workers=not args.no_plan_in_workers,
        resume=args.resume,
        max_steps=args.max_steps,
        checkpoint_every=args.checkpoint_every,
        log_every=max(1, args.log_every),
        progress=not args.no_progress,
    )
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
