"""Outputs and inputs through pyarrow.fs: a URI run writes what a path run writes, and on a
filesystem without atomic renames a unit counts only once the manifest records it."""

from __future__ import annotations

from pathlib import Path

import pyarrow.fs as pafs
import pyarrow.parquet as pq

from datagen.jobs.manifest import committed_names, read_manifest
from datagen.jobs.runner import discover_inputs, read_failures, run_stage
from datagen.jobs.units import plan_units
from schemas.storage import Storage
from tests.workflows.stages import KIND, text_inputs, text_stage


def _bytes(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock"}


def test_a_uri_run_writes_the_bytes_a_path_run_writes(tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 3)
    remote_items, failures = discover_inputs(f"file://{tmp_path / 'inputs'}", (".txt",), "text")
    assert not failures and all(item.filesystem is not None for item in remote_items)
    assert [u.key for u in plan_units(text_stage(), remote_items)] == [
        u.key for u in plan_units(text_stage(), items)]
    run_stage(text_stage(), items, tmp_path / "path", progress=False)
    summary = run_stage(text_stage(), remote_items, f"file://{tmp_path / 'uri'}",
                        progress=False)
    assert summary.ok and summary.computed == 3
    assert _bytes(tmp_path / "path") == _bytes(tmp_path / "uri")


def test_without_renames_a_shard_counts_once_the_manifest_records_it(tmp_path: Path) -> None:
    items = text_inputs(tmp_path / "inputs", 3)
    (tmp_path / "bucket").mkdir()
    bucket = Storage("run", pafs.SubTreeFileSystem(str(tmp_path / "bucket"),
                                                   pafs.LocalFileSystem()))
    assert bucket.local is None  # writes in place, as on object storage
    first = run_stage(text_stage(), items, bucket, progress=False)
    assert first.ok and first.computed == 3
    shards = tmp_path / "bucket" / "run" / KIND
    names = committed_names(bucket, KIND)
    assert sorted(p.name for p in shards.iterdir()) == sorted(names)
    # a killed run: one shard written but never recorded, one recorded shard gone
    (shards / "part-00007.parquet").write_bytes((shards / names[0]).read_bytes())
    (shards / names[1]).unlink()
    again = run_stage(text_stage(), items, bucket, progress=False)
    assert (again.computed, again.skipped) == (1, 2)
    assert names == committed_names(bucket, KIND)
    assert sorted(p.name for p in shards.iterdir()) == sorted(names)
    sources = [pq.read_table(shards / name)["source"][0].as_py() for name in names]
    assert sources == [item.source for item in items]
    assert len(read_manifest(bucket)["units"]) == 3 and read_failures(bucket).num_rows == 0
