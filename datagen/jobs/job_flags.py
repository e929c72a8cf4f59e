"""Command-line options every runner-backed stage shares (splits, sharding, engine), declared
once as JobOptions' fields so that `datagen STAGE` flags and a workflow's keys agree."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

from schemas.conventions import SPLITS
from schemas.engines import add_engine_options
from schemas.options import add_options, option


@dataclass(frozen=True)
class JobOptions:
    """How a stage's inputs are split and its units rerun (the shard size is per stage)."""

    split_by: str = field(default="auto", metadata=option(
        "group key kept within one split; family = held-out shape families whole in test, the "
        "other families split by subject; auto = family with a creatures metadata table, "
        "subject with a characters one, else the file stem",
        choices=("auto", "family", "subject", "stem", "source")))
    split_fractions: tuple[float, float, float] = field(
        default=(0.8, 0.1, 0.1), metadata=option("train, val and test shares",
                                                 metavar=("TRAIN", "VAL", "TEST")))
    only_splits: tuple[str, ...] = field(default=(), metadata=option(
        "run only the inputs that these splits get (the assignment a full run makes), e.g. "
        "test: a benchmark's test shards without tetrahedralizing the train set",
        choices=SPLITS, metavar="SPLIT", shown_default="every split"))
    retry_failed: bool = field(default=False, metadata=option(
        "recompute committed units that had failures"))
    quiet: bool = field(default=False, metadata=option("no progress bar"))


def add_job_options(parser: argparse.ArgumentParser, shard_size: int) -> None:
    """Add JobOptions' flags, --shard-size (default `shard_size`) and the engine options."""
    add_options(parser, JobOptions)
    parser.add_argument("--shard-size", type=int, default=shard_size,
                        help=f"meshes per shard, on average (default {shard_size})")
    add_engine_options(parser)
