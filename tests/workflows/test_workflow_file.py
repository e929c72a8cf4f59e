"""Workflow files: the shipped ones load, and a bad one is one line naming the key or path."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from datagen.jobs.manifest import committed_shards
from schemas.conventions import SPLITS, assign_split
from tests.conftest import run_datagen
from workflows.workflow_file import WorkflowError, check_workflow, load_workflow

WORKFLOWS = Path(__file__).resolve().parents[2] / "workflows"


def _base(tmp_path: Path) -> dict:
    (tmp_path / "meshes").mkdir(exist_ok=True)
    return {"seed": 0, "meshes": "meshes", "supervise": {"quality": "fast"}}


@pytest.mark.parametrize("name", ["demo", "benchmark", "benchmark-test", "ci"])
def test_the_shipped_workflows_load(name: str) -> None:
    workflow = load_workflow(WORKFLOWS / f"{name}.toml")
    assert workflow.source is not None and "supervise" in workflow.stages


def test_the_demo_puts_a_subject_in_every_split() -> None:
    workflow = load_workflow(WORKFLOWS / "demo.toml")
    command, values = workflow.source
    fractions = workflow.stages["supervise"]["split_fractions"]
    splits = {assign_split(f"subject-{s:04d}", workflow.seed, fractions)
              for s in range(values["subjects"])}
    assert command == "characters" and splits == set(SPLITS)


def test_the_benchmark_test_workflow_is_the_benchmarks_test_split() -> None:
    full = load_workflow(WORKFLOWS / "benchmark.toml")
    test = load_workflow(WORKFLOWS / "benchmark-test.toml")
    assert test.source == full.source
    assert test.stages["supervise"] == {**full.stages["supervise"], "only_splits": ("test",)}


def test_stage_tables_become_the_stage_values(tmp_path: Path) -> None:
    document = {**_base(tmp_path), "render": {"views": 2, "fill": [0.5, 0.8],
                                              "require_watertight": True},
                "splits": {"by": "stem", "fractions": [0.5, 0.25, 0.25], "only": ["test"]}}
    workflow = check_workflow(document, tmp_path / "w.toml")
    assert workflow.meshes == (tmp_path / "meshes").resolve() and workflow.source is None
    assert workflow.stages["render"] == {
        "views": 2, "fill": (0.5, 0.8), "require_watertight": True, "seed": 0,
        "split_by": "stem", "split_fractions": (0.5, 0.25, 0.25), "only_splits": ("test",)}


@pytest.mark.parametrize(("change", "message"), [
    ({"colour": "red"}, "unknown key 'colour'"),
    ({"render": {"viewz": 3}}, "unknown key 'render.viewz'"),
    ({"supervise": {"seed": 3}}, "unknown key 'supervise.seed'"),
    ({"ray": {"retries": 3}}, "unknown key 'ray.retries'"),
    ({"splits": {"fraction": [1, 0, 0]}}, "unknown key 'splits.fraction'"),
    ({"seed": "zero"}, "seed must be an integer, got 'zero'"),
    ({"render": {"views": 2.5}}, "render.views must be an integer, got 2.5"),
    ({"render": {"views": True}}, "render.views must be an integer, got True"),
    ({"render": {"fill": 0.5}}, "render.fill must be a list of 2 values, got 0.5"),
    ({"render": {"renderer": "blender"}}, "render.renderer must be one of mitsuba, pyrender"),
    ({"supervise": {"quality": 1}}, "supervise.quality must be a string, got 1"),
    ({"supervise": "fast"}, "supervise must be a table, got 'fast'"),
    ({"engine": "spark"}, "engine must be one of local, ray, got 'spark'"),
    ({"ray": {"unit_timeout": "1h"}}, "ray.unit_timeout must be a number, got '1h'"),
    ({"splits": {"fractions": [0.5, 0.5]}}, "splits.fractions must be three numbers"),
    ({"splits": {"only": ["tset"]}}, "splits.only must list some of ['train', 'val', 'test']"),
    ({"characters": {"subjects": 2}}, "give exactly one mesh source"),
    ({"meshes": "nowhere"}, "meshes: no directory "),
])
def test_a_bad_workflow_is_one_line_naming_the_key(tmp_path: Path, change: dict,
                                                   message: str) -> None:
    with pytest.raises(WorkflowError) as error:
        check_workflow({**_base(tmp_path), **change}, tmp_path / "w.toml")
    text = str(error.value)
    assert text.startswith("w.toml: ") and message in text and "\n" not in text


def test_datagen_run_reports_a_bad_workflow_on_one_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('seed = 0\nmeshes = "missing-folder"\n[supervise]\nquality = "fast"\n')
    done = run_datagen("run", str(path), "--out", str(tmp_path / "out"), check=False)
    missing = (tmp_path / "missing-folder").resolve()
    assert done.returncode == 2
    assert done.stderr.strip() == f"error: bad.toml: meshes: no directory {missing}"
    assert not (tmp_path / "out").exists()


def test_datagen_run_runs_the_stages_and_a_rerun_skips_them(tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "ball.ply")
    trimesh.creation.box([1.0, 0.6, 0.4]).export(meshes / "brick.ply")
    path = tmp_path / "tiny.toml"
    path.write_text('seed = 3\nmeshes = "meshes"\n[render]\nviews = 1\nsize = 32\n'
                    "query_points = 200\nsurface_points = 100\nshard_size = 1\n")
    out = tmp_path / "out"
    first = run_datagen("run", str(path), "--out", str(out), "--quiet")
    assert "2 units: 2 computed, 0 already committed" in first.stdout
    assert len(committed_shards(out / "render", "render")) == 2
    again = run_datagen("run", str(path), "--out", str(out), "--quiet")
    assert "2 units: 0 computed, 2 already committed" in again.stdout
