"""What every stage command over a folder of meshes does around its stage: find the meshes,
report the ones that cannot be read, run the stage on an engine and print one summary."""

from __future__ import annotations

import argparse
import sys

from datagen.geometry.meshes import MESH_EXTENSIONS
from datagen.jobs.report import failure_lines, shard_lines
from datagen.jobs.runner import RunSummary, run_stage
from datagen.jobs.sources import find_meshes
from datagen.jobs.splits import item_split
from datagen.jobs.units import InputItem, Stage
from schemas.engines import Engine, command_engine
from schemas.storage import absolute


def print_run_summary(summary: RunSummary, out: str, kinds: tuple[str, ...]) -> None:
    """Units computed and skipped, then each output kind's shards and the failures, once."""
    print(f"\n{summary.units} units: {summary.computed} computed, {summary.skipped} already "
          f"committed, in {summary.seconds:.1f} s; rows: {summary.rows}")
    for kind in kinds:
        if summary.rows.get(kind):
            print("\n".join(shard_lines(out, kind)))
    print("\n".join(failure_lines(out)))


def in_splits(items: list[InputItem], args: argparse.Namespace) -> list[InputItem]:
    """The inputs whose split (by `--split-by`, `--seed` and `--split-fractions`, as every
    row's own) is one of `--only-splits`."""
    fractions = tuple(args.split_fractions)
    return [item for item in items
            if item_split(item, args.split_by, args.seed, fractions)[1] in args.only_splits]


def run_mesh_stage(stage: Stage, args: argparse.Namespace, engine: Engine | None = None) -> int:
    """Run `stage` on the meshes of `args.meshes` into `args.out` with the shared job flags;
    returns the exit status (2: no meshes, 1: some input failed)."""
    items, input_failures = find_meshes(args.meshes, stage.name)
    if not items and not input_failures:
        print(f"error: no mesh files ({', '.join(MESH_EXTENSIONS)}) under {args.meshes}",
              file=sys.stderr)
        return 2
    if args.only_splits:
        found = len(items)
        items = in_splits(items, args)
        splits = f"the {' and '.join(args.only_splits)} split{'s' * (len(args.only_splits) > 1)}"
        if found and not items:
            print(f"error: none of the {found} meshes under {args.meshes} falls in {splits}; "
                  "check --seed, --split-by and --split-fractions", file=sys.stderr)
            return 2
        print(f"{len(items)} of {found} meshes in {splits}")
    for failure in input_failures:
        print(f"FAILED {failure['source']} [{failure['step']}] {failure['message']}",
              file=sys.stderr)
    with command_engine(args, engine) as runner:
        summary = run_stage(stage, items, args.out, engine=runner, progress=not args.quiet,
                            input_failures=input_failures, retry_failed=args.retry_failed,
                            inputs_root=absolute(args.meshes))
    print_run_summary(summary, args.out, stage.outputs)
    return 0 if summary.ok else 1
