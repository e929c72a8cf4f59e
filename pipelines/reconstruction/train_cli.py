"""`train recon`: fit an image reconstructor to `datagen render` shards.

Two models (`--model`): "layers" (the default), a U-Net that predicts peeled depth layers from
the renders' ray-cast layers, and "pifu", the pixel-aligned implicit function trained on the
sibling `recon_samples` folder's labelled points. Render with `datagen render --projection
orthographic` (the camera reconstructions are made with). `--shards` takes one or more
DATA/render folders (bodies and creatures, say).

Examples
--------
  train recon --shards DATA/render CREATURES/render --out runs/layers --threads 1
  train recon --shards DATA/render --out runs/layers --resume
  train recon --model pifu --shards DATA/render --out runs/recon --config cpu --threads 1
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from pipelines.reconstruction.checkpoints import load_recon_checkpoint, model_name
from pipelines.reconstruction.config import (
    LAYERED_PRESETS,
    MODELS,
    RECON_PRESETS,
    LayeredModelConfig,
    LayeredTrainConfig,
    ReconModelConfig,
    ReconTrainConfig,
)
from pipelines.reconstruction.loop import train_recon
from pipelines.trainer.command import (
    Trainer,
    run_trainer,
    start_configs,
    trainer_parser,
    with_flags,
)
from pipelines.trainer.control import TrainSummary
from pipelines.trainer.run_options import RunOptions, run_specs_without

# RunOptions' flags that mean something here (the sampling-plan switch is the Laplacian's).
_RUN_SPECS = run_specs_without("plan_in_workers")
_COMMON = dict(prog="train recon", description=__doc__ or "",
               shards_help="DATA/render folders written by `datagen render`", shards_type=Path,
               shards_nargs="+", load_checkpoint=load_recon_checkpoint, run_specs=_RUN_SPECS)
RECON_TRAINERS = {
    "layers": Trainer(presets=LAYERED_PRESETS, model_config=LayeredModelConfig,
                      train_config=LayeredTrainConfig, default_preset="cpu", **_COMMON),
    "pifu": Trainer(presets=RECON_PRESETS, model_config=ReconModelConfig,
                    train_config=ReconTrainConfig, **_COMMON),
}


def _model_choice(argv: Sequence[str]) -> str:
    """The --model of a command line (parsed alone, before the model's own flags exist)."""
    chooser = argparse.ArgumentParser(add_help=False)
    chooser.add_argument("--model", choices=MODELS, default="layers")
    return chooser.parse_known_args(argv)[0].model


def build_recon_parser(model: str = "layers") -> argparse.ArgumentParser:
    """The `train recon` command line of one model."""
    parser = trainer_parser(RECON_TRAINERS[model])
    parser.add_argument("--model", choices=MODELS, default="layers",
                        help="layers: peeled depth layers (U-Net); pifu: implicit function")
    return parser


def resolve_recon_configs(args: argparse.Namespace) -> tuple[object, object]:
    """The preset (or, on --resume without --config, the run's own configs) plus the flags
    given; a resumed run of the other model is a one-line error."""
    trainer = RECON_TRAINERS[args.model]
    if args.resume and (args.out / "last.pt").exists():
        held = model_name(load_recon_checkpoint(args.out / "last.pt"))
        if held != args.model:
            raise ValueError(f"{args.out / 'last.pt'} is a {held!r} reconstructor run; resume "
                             f"it with --model {held}")
    model, fit = start_configs(trainer, args)
    return with_flags(model, args), with_flags(fit, args)


def _describe(summary: TrainSummary) -> str:
    val = summary.val.get("loss")
    return f"val loss {val:.4f}, IoU {summary.val['iou']:.3f}, " if val is not None else ""


def recon_main(argv: Sequence[str]) -> int:
    """`train recon`; returns the exit status."""
    model = _model_choice(argv)
    args = build_recon_parser(model).parse_args(argv)

    def fit(options: RunOptions) -> TrainSummary:
        return train_recon(args.shards, args.out, *resolve_recon_configs(args), options)

    return run_trainer(RECON_TRAINERS[model], args, fit, _describe)
