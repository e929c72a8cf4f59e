"""The Ray engine on a local 2-CPU cluster: retries of a killed worker, a resumed driver,
per-unit timeouts, and byte-identical shards against the local engine."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

from datagen.jobs.manifest import committed_shards, read_manifest
from datagen.jobs.runner import read_failures, run_stage
from schemas.engines import LocalEngine
from tests.conftest import run_datagen
from tests.fixtures.meshes import write_good_meshes
from tests.workflows.stages import KIND, text_inputs, text_stage
from workflows.execute import run_workflow, stage_folders
from workflows.ray_engine import RayEngine
from workflows.workflow_file import check_workflow

REPO = Path(__file__).resolve().parents[2]
DRIVER = """
import sys
from pathlib import Path
from datagen.jobs.runner import discover_inputs, run_stage
from tests.workflows.stages import text_stage
from workflows.ray_engine import RayEngine
items, _ = discover_inputs(Path(sys.argv[1]), (".txt",), "text")
run_stage(text_stage(seconds=1.0), items, Path(sys.argv[2]), engine=RayEngine(sys.argv[3]),
          progress=False)
"""


def _sources(out: Path) -> list[str]:
    """Every row's source over the committed shards, in unit order."""
    return [row["source"] for shard in committed_shards(out, KIND)
            for row in pq.read_table(shard).to_pylist()]


def _files(out: Path) -> list[str]:
    """The shard files of `out`, which must be exactly the committed ones."""
    names = sorted(p.name for p in (out / KIND).iterdir())
    assert names == sorted(p.name for p in committed_shards(out, KIND))
    return names


def test_a_killed_worker_is_retried_and_nothing_is_lost_or_duplicated(
        ray_cluster: str, tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 4)
    marker = tmp_path / "crashed"
    stage = text_stage(crash_source=items[1].source, crash_marker=str(marker))
    summary = run_stage(stage, items, tmp_path / "out", engine=RayEngine(max_retries=2),
                        progress=False)
    assert marker.exists(), "the worker was never killed"
    assert summary.ok and (summary.computed, summary.skipped) == (4, 0)
    assert _sources(tmp_path / "out") == [item.source for item in items]
    assert len(_files(tmp_path / "out")) == 4


def test_a_killed_driver_resumes_from_the_committed_units(ray_cluster: str,
                                                          tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 8)
    out = tmp_path / "out"
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, str(tmp_path / "inputs"), str(out),
                               ray_cluster], cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        while len(read_manifest(out).get("units", {}) if (out / "manifest.json").exists()
                  else {}) < 2:
            assert driver.poll() is None, "the driver ended before it could be killed"
            assert time.monotonic() < deadline, "no unit committed in time"
            time.sleep(0.05)
    finally:
        driver.kill()
        driver.wait()
    before = len(read_manifest(out)["units"])
    assert 2 <= before < len(items)
    summary = run_stage(text_stage(seconds=0.0), items, out, engine=RayEngine(),
                        progress=False)
    assert summary.ok and summary.skipped == before
    assert summary.computed == len(items) - before
    assert _sources(out) == [item.source for item in items]
    assert len(_files(out)) == len(items)


def test_a_unit_past_the_timeout_is_a_failure_and_a_rerun_computes_it(
        ray_cluster: str, tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 1)
    out = tmp_path / "out"
    slow = run_stage(text_stage(seconds=60.0), items, out,
                     engine=RayEngine(unit_timeout=1.0), progress=False)
    assert not slow.ok and slow.computed == 0
    failure = read_failures(out).to_pylist()[0]
    assert (failure["source"], failure["step"], failure["error_class"]) == (
        items[0].source, "engine", "UnitTimeoutError")
    again = run_stage(text_stage(seconds=0.0), items, out, engine=RayEngine(), progress=False)
    assert again.ok and again.computed == 1 and read_failures(out).num_rows == 0


def test_in_flight_units_are_bounded_by_the_cluster(ray_cluster: str) -> None:
    assert RayEngine().slots() == 2
    assert RayEngine(cpus_per_unit=2).slots() == 1
    assert RayEngine(in_flight=5).slots() == 5


def _workflow(meshes: Path) -> dict:
    return {
        "seed": 1, "meshes": str(meshes), "splits": {"fractions": [0.5, 0.25, 0.25]},
        "supervise": {"quality": "fast", "shard_size": 1},
        "render": {"views": 2, "size": 48, "query_points": 500, "surface_points": 300,
                   "shard_size": 2},
    }


def test_local_and_ray_engines_write_byte_identical_shards(ray_cluster: str,
                                                           tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    write_good_meshes(tmp_path / "all")
    meshes.mkdir()
    for name in ("box.off", "sphere.stl", "torus.obj"):
        shutil.move(tmp_path / "all" / name, meshes / name)
    workflow = check_workflow(_workflow(meshes), tmp_path / "test.toml")
    assert run_workflow(workflow, tmp_path / "local", engine="local", quiet=True) == 0
    # the same cached tet meshes (fTetWild is not deterministic): Ray reads the local run's
    cache = Path("cache") / "tets"
    shutil.copytree(stage_folders(tmp_path / "local")["supervise"] / cache,
                    stage_folders(tmp_path / "ray")["supervise"] / cache)
    assert run_workflow(workflow, tmp_path / "ray", engine="ray", quiet=True) == 0
    compared = 0
    render_units = len(read_manifest(stage_folders(tmp_path / "local")["render"])["units"])
    for stage, kinds in (("supervise", ("supervision",)),
                         ("render", ("render", "recon_samples"))):
        local = stage_folders(tmp_path / "local")[stage]
        ray = stage_folders(tmp_path / "ray")[stage]
        assert read_manifest(local)["units"] == read_manifest(ray)["units"]
        for kind in kinds:
            shards = committed_shards(local, kind)
            assert [p.name for p in shards] == [p.name for p in committed_shards(ray, kind)]
            for shard in shards:
                assert shard.read_bytes() == (ray / kind / shard.name).read_bytes(), shard
                compared += 1
    assert compared == 3 + 2 * render_units  # a supervision shard per mesh, two per render unit


def test_local_pool_and_ray_agree_on_a_stage_without_native_code(ray_cluster: str,
                                                                 tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 3)
    pool = run_stage(text_stage(), items, tmp_path / "pool", engine=LocalEngine(workers=2),
                     progress=False)
    ray = run_stage(text_stage(), items, tmp_path / "ray", engine=RayEngine(), progress=False)
    for summary in (pool, ray):
        assert summary.ok and (summary.units, summary.computed, summary.skipped) == (3, 3, 0)
        assert summary.rows == {KIND: 3}
    names = _files(tmp_path / "pool")
    assert len(names) == 3 and names == _files(tmp_path / "ray")  # one shard per input
    for name in names:
        assert (tmp_path / "pool" / KIND / name).read_bytes() == (
            tmp_path / "ray" / KIND / name).read_bytes()


def test_an_address_nobody_answers_on_is_one_line(tmp_path: Path) -> None:
    write_good_meshes(tmp_path / "meshes")
    done = run_datagen("supervise", "--meshes", str(tmp_path / "meshes"), "--out",
                       str(tmp_path / "data"), "--engine", "ray", "--address", "127.0.0.1:1",
                       "--quiet", check=False)
    assert done.returncode == 2
    assert done.stderr.startswith("error: cannot reach a Ray cluster at 127.0.0.1:1: ")
    assert done.stderr.count("\n") == 1
