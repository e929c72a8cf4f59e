"""Command-line options every runner-backed stage shares (splits, sharding, engine)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager

from datagen.jobs.engines import ENGINES, Engine, make_engine


def add_engine_options(parser: argparse.ArgumentParser) -> None:
    """Add --engine, --address and --workers."""
    parser.add_argument("--engine", choices=ENGINES, default="local",
                        help="local: this machine's processes (--workers); ray: one Ray task "
                        "per work unit, a batch of inputs or a shape (default: %(default)s)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (with --engine ray; default: start a local "
                        "cluster of this machine's CPUs)")
    parser.add_argument("--workers", type=int, default=1,
                        help="local worker processes (with --engine local)")


def engine_from_args(args: argparse.Namespace) -> Engine:
    """The engine that --engine, --address and --workers name."""
    return make_engine(args.engine, workers=args.workers, address=args.address)


@contextmanager
def command_engine(args: argparse.Namespace, engine: Engine | None = None) -> Iterator[Engine]:
    """The engine a stage command runs on: the caller's (a workflow shares one across its
    stages), else the one its flags name, closed when the command ends."""
    if engine is not None:
        yield engine
        return
    with engine_from_args(args) as own:
        yield own


def add_job_options(parser: argparse.ArgumentParser, shard_size: int) -> None:
    """Add --split-by, --split-fractions, --shard-size, the engine options, --retry-failed,
    --quiet."""
    parser.add_argument("--split-by", choices=("auto", "family", "subject", "stem", "source"),
                        default="auto", help="group key kept within one split; family = "
                        "held-out shape families whole in test, the other families split by "
                        "subject; auto = family with a creatures metadata table, subject with a "
                        "characters one, else the file stem")
    parser.add_argument("--split-fractions", type=float, nargs=3, default=(0.8, 0.1, 0.1),
                        metavar=("TRAIN", "VAL", "TEST"), help="default: 0.8 0.1 0.1")
    parser.add_argument("--shard-size", type=int, default=shard_size,
                        help=f"meshes per shard (default {shard_size})")
    add_engine_options(parser)
    parser.add_argument("--retry-failed", action="store_true",
                        help="recompute committed units that had failures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
