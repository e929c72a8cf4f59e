"""Command-line options every runner-backed stage shares (splits, sharding, engine)."""

from __future__ import annotations

import argparse

from schemas.engines import add_engine_options, command_engine

# `command_engine` is imported from here by datagen/render/cli.py; the engine flags and the
# engine a command runs on are `schemas.engines`' now.
__all__ = ["add_job_options", "command_engine"]


def add_job_options(parser: argparse.ArgumentParser, shard_size: int) -> None:
    """Add --split-by, --split-fractions, --shard-size, the engine options, --retry-failed,
    --quiet."""
    parser.add_argument("--split-by", choices=("auto", "subject", "stem", "source"),
                        default="auto", help="group key kept within one split; auto = subject "
                        "when a characters metadata table is present, else the file stem")
    parser.add_argument("--split-fractions", type=float, nargs=3, default=(0.8, 0.1, 0.1),
                        metavar=("TRAIN", "VAL", "TEST"), help="default: 0.8 0.1 0.1")
    parser.add_argument("--shard-size", type=int, default=shard_size,
                        help=f"meshes per shard (default {shard_size})")
    add_engine_options(parser)
    parser.add_argument("--retry-failed", action="store_true",
                        help="recompute committed units that had failures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
