"""Work units are stable as a dataset grows: adding or removing one mesh recomputes only the
unit it falls into, and the same inputs give byte-identical shards whatever the run history."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import trimesh

from datagen.geometry.meshes import MESH_EXTENSIONS
from datagen.jobs.manifest import committed_shards
from datagen.jobs.runner import discover_inputs, run_stage
from datagen.jobs.units import InputItem, Rows, Stage, plan_units

KIND = "failures"  # a real shard kind with only string columns, so rows are easy to make


def vertex_count(item: InputItem, params: dict[str, Any]) -> Rows:
    """One row per mesh naming it and its vertex count: a cheap stage over real mesh files."""
    mesh = trimesh.load(item.path, process=False)
    row = {"stage": "count", "source": item.source, "source_sha256": item.sha256,
           "step": "count", "error_class": "", "message": str(len(mesh.vertices)), "unit": ""}
    return {KIND: [row]}


def count_stage() -> Stage:
    return Stage("count", (KIND,), {}, vertex_count, shard_size=4)


def write_meshes(folder: Path, names: list[str]) -> None:
    """A small sphere per name, its radius from the name's number (mesh-07.ply: 1.7)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        radius = 1.0 + int(name.split("-")[1].split(".")[0]) / 10
        trimesh.creation.icosphere(subdivisions=1, radius=radius).export(folder / name)


def meshes(folder: Path) -> list[InputItem]:
    items, failures = discover_inputs(folder, MESH_EXTENSIONS, "count")
    assert not failures
    return items


def shard_bytes(out: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in committed_shards(out, KIND)}


def test_adding_one_mesh_at_the_front_of_20_runs_exactly_one_unit(tmp_path: Path) -> None:
    write_meshes(tmp_path / "meshes", [f"mesh-{i:02d}.ply" for i in range(1, 21)])
    out = tmp_path / "data"
    first = run_stage(count_stage(), meshes(tmp_path / "meshes"), out, progress=False)
    assert first.ok and first.units > 2 and first.computed == first.units
    before = shard_bytes(out)
    write_meshes(tmp_path / "meshes", ["mesh-00.ply"])  # sorts before every other mesh
    grown = run_stage(count_stage(), meshes(tmp_path / "meshes"), out, progress=False)
    assert grown.ok and grown.computed == 1 and grown.skipped == grown.units - 1
    after = shard_bytes(out)
    assert len(set(after) - set(before)) == 1  # one new shard; the others kept as they were
    assert all(after[name] == data for name, data in before.items() if name in after)
    assert sum(grown.rows.values()) == 21


def test_removing_a_mesh_recomputes_only_its_unit(tmp_path: Path) -> None:
    names = [f"mesh-{i:02d}.ply" for i in range(20)]
    write_meshes(tmp_path / "meshes", names)
    out = tmp_path / "data"
    first = run_stage(count_stage(), meshes(tmp_path / "meshes"), out, progress=False)
    (tmp_path / "meshes" / names[10]).unlink()
    shrunk = run_stage(count_stage(), meshes(tmp_path / "meshes"), out, progress=False)
    assert shrunk.ok and shrunk.computed == 1
    assert shrunk.units in (first.units, first.units - 1)
    assert shrunk.skipped == shrunk.units - 1 and sum(shrunk.rows.values()) == 19


def test_the_same_inputs_give_byte_identical_shards_whatever_came_before(
        tmp_path: Path) -> None:
    names = [f"mesh-{i:02d}.ply" for i in range(12)]
    write_meshes(tmp_path / "all", names)
    write_meshes(tmp_path / "grown", names[3:])
    run_stage(count_stage(), meshes(tmp_path / "grown"), tmp_path / "grown-data",
              progress=False)
    write_meshes(tmp_path / "grown", names[:3])
    run_stage(count_stage(), meshes(tmp_path / "grown"), tmp_path / "grown-data",
              progress=False)
    run_stage(count_stage(), meshes(tmp_path / "all"), tmp_path / "all-data", progress=False)
    assert shard_bytes(tmp_path / "grown-data") == shard_bytes(tmp_path / "all-data")


def test_units_hold_shard_size_inputs_on_average() -> None:
    items = [InputItem(Path(f"{i}.ply"), f"shape-{i:04d}.ply", "0" * 64) for i in range(2000)]
    units = plan_units(count_stage(), items)
    assert 400 <= len(units) <= 600  # 2000 inputs / shard_size 4
    assert [item for unit in units for item in unit.items] == items
    singles = plan_units(Stage("count", (KIND,), {}, vertex_count, shard_size=1), items)
    assert [len(unit.items) for unit in singles] == [1] * 2000
