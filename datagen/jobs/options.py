"""Command-line options every runner-backed stage shares (splits, sharding, workers)."""

from __future__ import annotations

import argparse


def add_job_options(parser: argparse.ArgumentParser, shard_size: int) -> None:
    """Add --split-by, --split-fractions, --shard-size, --workers, --retry-failed, --quiet."""
    parser.add_argument("--split-by", choices=("auto", "subject", "stem", "source"),
                        default="auto", help="group key kept within one split; auto = subject "
                        "when a characters metadata table is present, else the file stem")
    parser.add_argument("--split-fractions", type=float, nargs=3, default=(0.8, 0.1, 0.1),
                        metavar=("TRAIN", "VAL", "TEST"), help="default: 0.8 0.1 0.1")
    parser.add_argument("--shard-size", type=int, default=shard_size,
                        help=f"meshes per shard (default {shard_size})")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes")
    parser.add_argument("--retry-failed", action="store_true",
                        help="recompute committed units that had failures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
