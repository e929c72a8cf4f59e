"""Running a workflow: its mesh source, then its stages, in order, on one engine.

Layout under `--out` (a folder or a `pyarrow.fs` URI): `meshes/` (when the workflow makes its
meshes), `data/` (supervise: `data/supervision/part-*.parquet`, what `train --shards` and
`popout evaluate` read) and `render/` (`render/render/` and `render/recon_samples/`). Every
stage runs the same `datagen.cli.STAGES` command that `datagen STAGE` runs, with the workflow's
values and one engine shared by all, so a rerun skips what is committed and resumes a killed
run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from datagen.cli import STAGES
from schemas.engines import Engine, make_engine
from schemas.storage import is_uri
from workflows.workflow_file import Workflow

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
                    workers: int | None = None) -> tuple[Engine, dict[str, Any]]:
    """The engine of a run (command-line choices over the file's) and the values of the engine
    flags the stages see."""
    name = engine or workflow.engine
    address = address or workflow.address
    workers = workers or workflow.workers
    options: dict[str, Any] = dict(workflow.ray) if name == "ray" else {}
    flags = {"engine": name, "workers": workers, "address": address}
    return make_engine(name, workers=workers, address=address, **options), flags


def workflow_steps(workflow: Workflow, out: str | Path) -> list[tuple[str, dict[str, Any]]]:
    """The stage commands of a run into `out` in order, each with its values and folders."""
    meshes = workflow.meshes or below(out, "meshes")
    steps = []
    if workflow.source is not None:
        command, values = workflow.source
        steps.append((command, {**values, "out": meshes}))
    for stage, values in workflow.stages.items():
        steps.append((stage, {**values, "meshes": meshes, "out": stage_folders(out)[stage]}))
    return steps


def run_workflow(workflow: Workflow, out: str | Path, engine: str | None = None,
                 address: str | None = None, workers: int | None = None,
                 quiet: bool = False) -> int:
    """Run every step of `workflow` into `out`; the exit status is the worst step's (1 when
    some input failed, the failures tables say which)."""
    status = 0
    runner, engine_flags = workflow_engine(workflow, engine, address, workers)
    with runner:
        for command, values in workflow_steps(workflow, out):
            print(f"== datagen {command} --out {values['out']}", flush=True)
            stage = STAGES[command]
            code = stage.run(stage.namespace({**values, **engine_flags, "quiet": quiet}), runner)
            if code >= 2:
                return code
            status = max(status, code)
    return status
