"""The `datagen` console script: the stage commands of `datagen.cli`, and `datagen run`, which
runs a workflow file (the workflow layer sits above the stages, so it extends their parser)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from datagen.cli import build_parser as stage_parser
from datagen.cli import run_command
from schemas.engines import ENGINES
from schemas.storage import location
from workflows.execute import run_workflow
from workflows.workflow_file import load_workflow


def _run(args: argparse.Namespace) -> int:
    workflow = load_workflow(args.workflow)
    return run_workflow(workflow, args.out, engine=args.engine, address=args.address,
                        workers=args.workers, quiet=args.quiet)


def add_run(commands: argparse._SubParsersAction) -> None:
    """Register `datagen run`."""
    parser = commands.add_parser(
        "run", help="run a workflow file: mesh source, supervise, render, in order",
        description="Run the stages a workflow TOML file names (see workflows/*.toml) into "
        "OUT/meshes, OUT/data and OUT/render, skipping committed units, so a rerun resumes. "
        "The file is checked first: an unknown key, a wrong type or a missing path is one "
        "line naming it.")
    parser.add_argument("workflow", type=Path, help="workflow file, e.g. workflows/demo.toml")
    parser.add_argument("--out", type=location, required=True,
                        help="output folder or pyarrow.fs URI")
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="local or ray (default: the file's engine, else local)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (default: the file's, else a local cluster)")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: the file's, else 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=_run)


def build_parser() -> argparse.ArgumentParser:
    """The `datagen` parser: every stage command and `run`."""
    return stage_parser(add_run)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `datagen` console script."""
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
