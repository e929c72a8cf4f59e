"""Running a workflow: its mesh source, then its stages, in order, on one engine.

Layout under `--out` (a folder or a `pyarrow.fs` URI): `meshes/` (when the workflow makes its
meshes), `data/` (supervise: `data/supervision/part-*.parquet`, what `train --shards` and
`popout evaluate` read) and `render/` (`render/render/` and `render/recon_samples/`). Every
stage is the same command line `datagen STAGE` runs, so a rerun skips what is committed and
resumes a killed run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from schemas.engines import Engine, make_engine
from schemas.storage import is_uri
from workflows.recipe import Workflow

FOLDERS = {"supervise": "data", "render": "render"}


def below(out: str | Path, name: str) -> str | Path:
    """A folder below a run's output folder or URI."""
    if is_uri(out):
        return f"{str(out).rstrip('/')}/{name}"
    return Path(out).resolve() / name


def stage_folders(out: str | Path) -> dict[str, str | Path]:
    """Where each stage of a workflow run into `out` (a folder or a URI) writes."""
    return {stage: below(out, folder) for stage, folder in FOLDERS.items()}


def workflow_engine(workflow: Workflow, engine: str | None = None, address: str | None = None,
                    workers: int | None = None) -> tuple[Engine, list[str]]:
    """The engine of a run (command-line choices over the file's) and its flags for the stage
    command lines."""
    name = engine or workflow.engine
    address = address or workflow.address
    workers = workers or workflow.workers
    options: dict[str, Any] = dict(workflow.ray) if name == "ray" else {}
    flags = ["--engine", name, "--workers", str(workers)]
    if address:
        flags += ["--address", address]
    return make_engine(name, workers=workers, address=address, **options), flags


def run_workflow(workflow: Workflow, out: str | Path, engine: str | None = None,
                 address: str | None = None, workers: int | None = None,
                 quiet: bool = False) -> int:
    """Run every step of `workflow` into `out`; the exit status is the worst step's (1 when
    some input failed, the failures tables say which)."""
    from datagen.cli import build_parser

    meshes = workflow.meshes or below(out, "meshes")
    quiet_flag = ["--quiet"] if quiet else []
    status = 0
    runner, engine_flags = workflow_engine(workflow, engine, address, workers)
    with runner:
        steps = []
        if workflow.source is not None:
            command, flags = workflow.source
            extra = engine_flags if command == "characters" else []
            steps.append([command, *flags, *extra, "--out", str(meshes), *quiet_flag])
        for stage, flags in workflow.stages.items():
            steps.append([stage, *flags, *engine_flags, "--meshes", str(meshes),
                          "--out", str(stage_folders(out)[stage]), *quiet_flag])
        for argv in steps:
            print(f"== datagen {' '.join(argv)}", flush=True)
            args = build_parser().parse_args(argv)
            code = args.func(args, runner) if hasattr(args, "engine") else args.func(args)
            if code >= 2:
                return code
            status = max(status, code)
    return status
