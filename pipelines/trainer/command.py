"""What `train laplacian` and `train recon` share on the command line: the parser's shape (the
shards, the run folder, a preset, the configs' option flags, execution flags), the configs a
run starts from, and how a finished, stopped or failed run is reported."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pipelines.trainer.control import TrainSummary
from pipelines.trainer.run_options import RunOptions
from schemas.options import Option, add_options, option_values


@dataclass(frozen=True)
class Trainer:
    """One network's trainer command: its name, the help of its --shards (and the type that
    parses it), its presets (name: (model config, training config)), its two config classes,
    how to read a run's checkpoint, which RunOptions flags apply (None: all), the preset a run
starts from without --config, and how many --shards folders it takes (argparse's nargs)."""

    prog: str
    description: str
    shards_help: str
    shards_type: Callable[[str], Any]
    presets: Mapping[str, tuple[Any, Any]]
    model_config: type
    train_config: type
    load_checkpoint: Callable[[Path], dict[str, Any]]
    run_specs: Mapping[str, Option] | None = None
    default_preset: str = "paper"
    shards_nargs: str | None = None


def trainer_parser(trainer: Trainer) -> argparse.ArgumentParser:
    """The command line: model and training flags come from the configs' option fields and
    override the preset only when given; execution flags come from RunOptions."""
    parser = argparse.ArgumentParser(prog=trainer.prog, description=trainer.description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shards", type=trainer.shards_type, required=True,
                        nargs=trainer.shards_nargs, help=trainer.shards_help)
    parser.add_argument("--out", type=Path, required=True,
                        help="run folder: checkpoints last.pt/best.pt, metrics.csv")
    parser.add_argument("--config", choices=sorted(trainer.presets),
                        help=f"preset to start from (default: {trainer.default_preset}; on "
                             "--resume: the run's own)")
    add_options(parser.add_argument_group("model (overrides the preset)"), trainer.model_config,
                override=True)
    add_options(parser.add_argument_group("training (overrides the preset)"),
                trainer.train_config, override=True)
    run = parser.add_argument_group("execution (does not change the result)")
    add_options(run, RunOptions, specs=trainer.run_specs)
    run.add_argument("--threads", type=int, help="CPU threads for torch (default: torch's)")
    return parser


def start_configs(trainer: Trainer, args: argparse.Namespace) -> tuple[Any, Any]:
    """The (model, training) configs a run starts from before the flags given: on --resume
    without --config the run's own (from its last.pt), else the preset (default: the
    trainer's `default_preset`)."""
    if args.resume and args.config is None:
        state = trainer.load_checkpoint(args.out / "last.pt")
        return (trainer.model_config.from_dict(json.loads(state["model_config"])),
                trainer.train_config.from_dict(json.loads(state["train_config"])))
    return trainer.presets[args.config or trainer.default_preset]


def with_flags(config: Any, args: argparse.Namespace, **extra: Any) -> Any:
    """`config` with the option flags given on the command line (and `extra`) replaced."""
    return dataclasses.replace(config, **{**option_values(args, type(config)), **extra})


def run_trainer(trainer: Trainer, args: argparse.Namespace,
                fit: Callable[[RunOptions], TrainSummary],
                describe: Callable[[TrainSummary], str]) -> int:
    """Run `fit` with the execution flags and report it; returns the exit status: 0 done, 2 a
    bad input (one line), 130 stopped early (continue with --resume). `describe` gives the
    validation part of the closing line."""
    if args.threads:
        torch.set_num_threads(args.threads)
    run = option_values(args, RunOptions, specs=trainer.run_specs)
    options = RunOptions(**{**run, "log_every": max(1, run["log_every"])})
    try:
        summary = fit(options)
    except ValueError as exc:
        print(f"{trainer.prog}: error: {exc}", file=sys.stderr)
        return 2
    if int(os.environ.get("RANK", "0")) != 0:
        return 0
    step = summary.progress.global_step
    if summary.stopped_early and (args.max_steps is None or step < args.max_steps):
        print(f"{trainer.prog}: stopped at step {step}; continue with --resume", file=sys.stderr)
        return 130
    print(f"{trainer.prog}: {step} steps, {summary.progress.epoch} epochs, {describe(summary)}"
          f"checkpoints in {args.out}")
    return 0
