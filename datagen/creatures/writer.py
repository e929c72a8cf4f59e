"""The `creatures` stage: instances of shape families in several poses, written as meshes with
a metadata table (schema ``schemas/creatures.json``), one instance per engine task.

Layout under `out` (a folder or a `pyarrow.fs` URI)::

    <family>/<family>-IIII/pose-PP.ply    one closed solid per pose (binary PLY, metres)
    <family>/<family>-IIII/instance.json  written after the instance's meshes: its rows
    metadata.parquet                      the rows of every finished instance in the folder
                                          (this run's and earlier runs'), written last, whole
    failures.parquet                      instances that could not be made (when any)

Resumption: a folder written with another seed is refused up front; an instance whose
``instance.json`` is there (same seed and pose count) is not made again; an existing mesh with
the same bytes is kept, one with other bytes (another run) is an error. Every file is written
whole (renamed into place locally). An instance that fails (its parts not one solid, a pose
not closed, a broken ``instance.json``) becomes a failures row and the batch goes on.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import trimesh
from tqdm import tqdm

from datagen.creatures.instance import Instance, make_instance
from datagen.creatures.registry import FAMILIES
from schemas import table_from_rows
from schemas.engines import Engine, LocalEngine, report_progress
from schemas.storage import Storage

KIND = "creatures"
METADATA_FILE = "metadata.parquet"
FAILURES_FILE = "failures.parquet"
MARKER = "instance.json"


@dataclass(frozen=True)
class Task:
    """One instance to make: family name and index."""

    family: str
    index: int

    @property
    def subject(self) -> str:
        """The instance id, e.g. robots-0003."""
        return f"{self.family}-{self.index:04d}"

    @property
    def folder(self) -> str:
        """The instance's folder below the output, e.g. robots/robots-0003."""
        return f"{self.family}/{self.subject}"


def ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary little-endian PLY of one mesh, vertex order kept (no merging or reordering)."""
    mesh = trimesh.Trimesh(vertices=vertices.astype(np.float32), faces=faces, process=False)
    return mesh.export(file_type="ply", encoding="binary", vertex_normal=False)


def store_mesh(out: Storage, relative: str, data: bytes) -> None:
    """Write a mesh unless an identical file is there; refuse to overwrite another run's."""
    if out.exists(relative):
        if out.read_bytes(relative) != data:
            raise ValueError(f"{out.path(relative)} exists but differs from what this run makes "
                             "(another seed or version wrote it): use a fresh --out folder")
        return
    out.write_bytes(data, relative)


def instance_rows(instance: Instance, seed: int) -> list[dict[str, Any]]:
    """The metadata rows of every pose of an instance."""
    rows = []
    for p, pose in enumerate(instance.poses):
        gaps = {name: round(gap, 6) for name, gap in pose.gaps.items()}
        rows.append({
            "file": f"{instance.family}/{instance.subject}/pose-{p:02d}.ply",
            "family": instance.family,
            "subject": instance.subject,
            "pose": f"pose-{p:02d}",
            "seed": seed,
            "topology": instance.subject,
            "pose_family": pose.draw.family,
            "contact": pose.draw.contact,
            "params": json.dumps(dataclasses.asdict(instance.params)),
            "pose_angles": json.dumps({k: round(v, 4) for k, v in pose.draw.angles.items()}),
            "gaps": json.dumps(gaps),
            "contact_gap": min(gaps.values()) if gaps else None,
            "n_vertices": len(pose.vertices),
            "n_faces": len(instance.rest.faces),
            "watertight": pose.report.watertight,
            "bodies": pose.report.bodies,
            "volume": pose.report.volume,
            "buried_fraction": pose.report.buried_fraction,
        })
    return rows


def _finished_rows(out: Storage, task: Task, poses: int, seed: int) -> list[dict] | None:
    """The rows of an instance a previous run finished with the same settings, else None."""
    marker = f"{task.folder}/{MARKER}"
    if not out.exists(marker):
        return None
    done = json.loads(out.read_bytes(marker))
    if done["seed"] != seed:
        raise ValueError(f"{out.path(marker)} was written with seed {done['seed']}, not {seed}: "
                         "use a fresh --out folder")
    return done["rows"] if done["poses"] == poses else None


def write_instance(task: Task, out: Storage, poses: int, seed: int) -> dict[str, Any]:
    """Make and write one instance (an engine task): {"rows": [...]} or {"failure": {...}}."""
    try:
        rows = _finished_rows(out, task, poses, seed)
        if rows is None:
            instance = make_instance(FAMILIES[task.family], task.index, poses, seed)
            rows = instance_rows(instance, seed)
            out.makedirs(task.folder)
            for row, pose in zip(rows, instance.poses, strict=True):
                store_mesh(out, row["file"], ply_bytes(pose.vertices, instance.rest.faces))
            marker = {"seed": seed, "poses": poses, "rows": rows}
            out.write_bytes(json.dumps(marker, sort_keys=True).encode(), task.folder, MARKER)
        result: dict[str, Any] = {"rows": rows}
    except Exception as exc:  # one bad instance must not end the batch
        result = {"failure": {"stage": KIND, "source": task.folder, "source_sha256": None,
                              "step": "generate", "error_class": type(exc).__name__,
                              "message": str(exc).splitlines()[0] if str(exc) else "",
                              "unit": task.subject}}
    report_progress(1)
    return result


@dataclass(frozen=True)
class CreaturesSummary:
    """What a run wrote: metadata path, this run's meshes and instances, the failures' rows."""

    metadata: str
    meshes: int
    instances: int
    failures: list[dict[str, Any]]


def earlier_rows(store: Storage, tasks: list[Task], seed: int
                 ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows of the instances finished under `store` by earlier runs that are not among
    `tasks` (other families, more instances), so the metadata table lists everything there;
    and a failures row for each such instance whose ``instance.json`` cannot be read."""
    mine = {task.folder for task in tasks}
    rows, failures = [], []
    for family in FAMILIES:
        for subject in store.names(family):
            folder = f"{family}/{subject}"
            if folder in mine or not store.exists(folder, MARKER):
                continue
            try:
                done = json.loads(store.read_bytes(folder, MARKER))
                if done["seed"] != seed:
                    raise ValueError(f"written with seed {done['seed']}, not {seed}")
                rows += done["rows"]
            except (ValueError, KeyError) as exc:
                failures.append({"stage": KIND, "source": folder, "source_sha256": None,
                                 "step": "read", "error_class": type(exc).__name__,
                                 "message": str(exc).splitlines()[0], "unit": subject})
    return rows, failures


def check_seed(store: Storage, seed: int) -> None:
    """ValueError when `store` holds another seed's run (its metadata table says so)."""
    if not store.exists(METADATA_FILE):
        return
    with store.open(METADATA_FILE) as handle:
        seeds = set(pq.read_table(handle, columns=["seed"])["seed"].to_pylist())
    if seeds - {seed}:
        raise ValueError(f"{store.path(METADATA_FILE)} was written with seed "
                         f"{min(seeds - {seed})}, not {seed}: use a fresh --out folder")


def check_families(names: list[str]) -> list[str]:
    """`names` in registry order, or ValueError naming an unknown family."""
    unknown = sorted(set(names) - set(FAMILIES))
    if unknown:
        raise ValueError(f"unknown family {unknown[0]!r}; the families are "
                         f"{', '.join(FAMILIES)}")
    return [name for name in FAMILIES if name in names]


def write_creatures(out: str | Path, families: list[str], per_family: int, poses: int,
                    seed: int, progress: bool = True,
                    engine: Engine | None = None) -> CreaturesSummary:
    """Write `per_family` instances of each of `families` in `poses` poses under `out` (a
    folder or URI), one instance per task of `engine` (default: in-process)."""
    if per_family < 1 or poses < 1:
        raise ValueError(f"--per-family and --poses must be at least 1, got {per_family} and "
                         f"{poses}")
    if seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {seed}")
    tasks = [Task(family, i) for family in check_families(families) for i in range(per_family)]
    store = Storage(out)
    if store.exists() and not store.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder for the meshes")
    check_seed(store, seed)
    store.makedirs()
    engine = engine or LocalEngine()
    results: list[dict[str, Any]] = [{} for _ in tasks]
    work = functools.partial(write_instance, out=store, poses=poses, seed=seed)
    with tqdm(total=len(tasks), desc="creatures", unit="instance", disable=not progress) as bar:
        for outcome in engine.map(work, tasks, bar.update):
            task = tasks[outcome.index]
            results[outcome.index] = outcome.value if outcome.error is None else {"failure": {
                "stage": KIND, "source": task.folder, "source_sha256": None, "step": "engine",
                "error_class": type(outcome.error).__name__, "message": str(outcome.error),
                "unit": task.subject}}
            if not engine.live_progress:
                bar.update()
    rows = [row for result in results for row in result.get("rows", [])]
    failures = [result["failure"] for result in results if "failure" in result]
    made = len(tasks) - len(failures)
    earlier, unreadable = earlier_rows(store, tasks, seed)
    order = {name: i for i, name in enumerate(FAMILIES)}
    table_rows = sorted(rows + earlier, key=lambda r: (order[r["family"]], r["file"]))
    failures += unreadable
    store.write_table(table_from_rows(table_rows, KIND), METADATA_FILE)
    if failures:
        store.write_table(table_from_rows(failures, "failures"), FAILURES_FILE)
    elif store.exists(FAILURES_FILE):
        store.delete(FAILURES_FILE)
    return CreaturesSummary(store.path(METADATA_FILE), len(rows), made, failures)
