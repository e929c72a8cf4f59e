"""Unit keys and resumption of the job runner, with a small real stage, real Parquet shards and
the real schemas package (a copied one with a bumped version, imported by a child Python)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

import schemas
from datagen.jobs.manifest import committed_shards, read_manifest
from datagen.jobs.runner import discover_inputs, run_stage
from datagen.jobs.units import InputItem, Rows, Stage, plan_units

REPO = Path(__file__).resolve().parents[2]
KIND = "failures"  # a real shard kind with only string columns, so rows are easy to make
CHILD = """
import json, sys
from pathlib import Path
import schemas
from datagen.jobs.runner import discover_inputs, run_stage
from datagen.jobs.units import plan_units
from tests.datagen.test_runner import echo_stage
items, _ = discover_inputs(Path(sys.argv[1]), (".txt",), "echo")
report = {"schemas": schemas.__file__, "keys": [u.key for u in plan_units(echo_stage(), items)]}
if len(sys.argv) > 2:
    summary = run_stage(echo_stage(), items, Path(sys.argv[2]), progress=False)
    report.update(computed=summary.computed, skipped=summary.skipped)
print(json.dumps(report))
"""


def echo(item: InputItem, params: dict[str, Any]) -> Rows:
    """One row per input naming it: the stage under test."""
    row = {"stage": "echo", "source": item.source, "source_sha256": item.sha256, "step": "echo",
           "error_class": "", "message": params["word"], "unit": ""}
    return {KIND: [row]}


def echo_stage() -> Stage:
    return Stage("echo", (KIND,), {"word": "hello"}, echo, shard_size=2)


@pytest.fixture
def inputs(tmp_path: Path) -> Path:
    root = tmp_path / "inputs"
    root.mkdir()
    for name in ("a", "b", "c"):
        (root / f"{name}.txt").write_text(name)
    return root


def schemas_copy(tmp_path: Path, bump: int) -> Path:
    """A folder holding a copy of the schemas package with KIND's version raised by `bump`."""
    folder = tmp_path / f"schemas-plus-{bump}"
    shutil.copytree(REPO / "schemas", folder / "schemas",
                    ignore=shutil.ignore_patterns("__pycache__"))
    path = folder / "schemas" / f"{KIND}.json"
    document = json.loads(path.read_text())
    document["version"] += bump
    path.write_text(json.dumps(document))
    return folder


def in_child(schemas_folder: Path, *args: Path) -> dict[str, Any]:
    """Plan (and with an out folder, run) the echo stage in a child Python that imports the
    schemas package from `schemas_folder`."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(schemas_folder), str(REPO)])}
    done = subprocess.run([sys.executable, "-c", CHILD, *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=schemas_folder, check=False)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert Path(report["schemas"]).is_relative_to(schemas_folder)
    return report


def test_unit_keys_change_with_the_output_schema_version(inputs: Path, tmp_path: Path) -> None:
    items, _ = discover_inputs(inputs, (".txt",), "echo")
    keys = [unit.key for unit in plan_units(echo_stage(), items)]
    assert in_child(schemas_copy(tmp_path, 0), inputs)["keys"] == keys
    bumped = in_child(schemas_copy(tmp_path, 1), inputs)["keys"]
    assert len(bumped) == len(keys) and not set(bumped) & set(keys)


def test_a_rerun_after_a_schema_bump_recomputes_every_unit(inputs: Path, tmp_path: Path) -> None:
    items, _ = discover_inputs(inputs, (".txt",), "echo")
    out = tmp_path / "data"
    units = len(plan_units(echo_stage(), items))
    first = run_stage(echo_stage(), items, out, progress=False)
    assert (first.computed, first.skipped) == (units, 0)
    again = run_stage(echo_stage(), items, out, progress=False)
    assert (again.computed, again.skipped) == (0, units)
    version = schemas.schema_version(KIND)
    bumped = in_child(schemas_copy(tmp_path, 1), inputs, out)
    assert (bumped["computed"], bumped["skipped"]) == (units, 0)
    assert read_manifest(out)["schemas"] == {KIND: version + 1}
    shards = committed_shards(out, KIND)
    assert len(shards) == units and sorted(p.name for p in (out / KIND).iterdir()) == sorted(
        p.name for p in shards)
    for shard in shards:
        found = pq.read_schema(shard).metadata[schemas.VERSION_KEY]
        assert found == str(version + 1).encode()
