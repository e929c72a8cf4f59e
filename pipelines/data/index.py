"""The one index of a `DATA/supervision` folder that training and evaluation both read.

Indexing checks every shard's kind and version and reads only the small columns, so it is
cheap; the heavy columns of a row are read later, by whoever needs them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TypeVar

import numpy as np
import pyarrow.fs as pafs
import pyarrow.parquet as pq

import schemas
from schemas.conventions import check_split, label_scales, shape_family
from schemas.storage import Storage, is_uri

KIND = "supervision"
INDEX_COLUMNS = ["sample_id", "mesh_id", "split", "subject", "pose", "topology", "pose_family",
                 "contact_gap", "n_points", "k", "group"]

Item = TypeVar("Item")


def spread(items: Sequence[Item], count: int | None) -> list[Item]:
    """`count` items evenly spaced over `items`, first and last included (all of them when
    `count` is None or not smaller): a `--max-shapes` / `--max-views` subset that covers every
    subject of a split stored subject by subject, not only the first."""
    if count is None or count >= len(items):
        return list(items)
    return [items[i] for i in np.linspace(0, len(items) - 1, count).round().astype(int)]


@dataclass(frozen=True)
class RowRef:
    """Where one row lives (shard, row group, row within it), and what identifies it (the
    shape family of a row split by family, `schemas.conventions.shape_family`)."""

    path: str | Path
    group: int
    row: int
    sample_id: str
    mesh_id: str
    subject: str | None
    pose: str | None
    topology: str | None
    n_points: int
    pose_family: str | None = None
    contact_gap: float | None = None
    family: str | None = None


def spread_shapes(refs: Sequence[RowRef], count: int | None) -> list[RowRef]:
    """`spread` over rows sorted by mesh id, so that `--max-shapes` picks the same shapes
    however the shards were written (their files are named by content, and a resumed supervise
    commits its units in any order)."""
    return spread(sorted(refs, key=lambda r: (r.mesh_id, str(r.path), r.group, r.row)), count)


@dataclass(frozen=True)
class RowGroup:
    """Rows of one split inside one Parquet row group."""

    path: str | Path
    index: int
    rows: tuple[int, ...]


@dataclass(frozen=True)
class ShardIndex:
    """The rows of one split, the KNN size k of the data, and the label scale columns."""

    refs: tuple[RowRef, ...]
    k: int
    scales: dict[str, str]

    @property
    def n_rows(self) -> int:
        return len(self.refs)

    @cached_property
    def groups(self) -> tuple[RowGroup, ...]:
        """The split's rows grouped by the Parquet row group holding them, in file order."""
        grouped: dict[tuple[str | Path, int], list[int]] = {}
        for ref in self.refs:
            grouped.setdefault((ref.path, ref.group), []).append(ref.row)
        return tuple(RowGroup(path, group, tuple(rows)) for (path, group), rows in grouped.items())


def find_shards(directory: str | Path, kind: str = KIND,
                stage: str = "datagen supervise") -> list[str | Path]:
    """The Parquet shards of a `DATA/<kind>` folder (a local path or a `pyarrow.fs` URI) that
    `stage` writes, in name order: Paths for a local folder, URIs for any other."""
    storage = Storage(directory)
    if not storage.is_dir():
        raise ValueError(f"shard directory {directory} does not exist; run `{stage}` first")
    names = [name for name in storage.names() if name.endswith(".parquet")]
    if not names:
        raise ValueError(f"no {kind} shards (*.parquet) in {directory}; run `{stage}` first")
    if is_uri(directory):
        return [f"{str(directory).rstrip('/')}/{name}" for name in names]
    return [Path(directory) / name for name in names]


def open_shard(path: str | Path) -> pq.ParquetFile:
    """A shard found by `find_shards`, opened for reading row groups."""
    if not is_uri(path):
        return pq.ParquetFile(path)
    filesystem, inner = pafs.FileSystem.from_uri(str(path))
    return pq.ParquetFile(filesystem.open_input_file(inner))


def index_shards(directories: str | Path | Sequence[str | Path], split: str) -> ShardIndex:
    """Check every shard's contract and list the rows of `split` of one or more
    `DATA/supervision` folders (training on a mix reads several; they must agree on the KNN
    size and on how labels are normalized)."""
    check_split(split)
    folders = [directories] if isinstance(directories, str | Path) else list(directories)
    refs, ks, scales = [], set(), None
    for path in (shard for folder in folders for shard in find_shards(folder)):
        file = open_shard(path)
        schemas.check_version(file.schema_arrow, KIND, where=str(path))
        these = label_scales(schemas.schema_metadata(file.schema_arrow), file.schema_arrow.names)
        if scales is not None and these != scales:
            raise ValueError(f"{path} normalizes labels by {these} but an earlier shard by "
                             f"{scales}; train on shards of one schema")
        scales = these
        for group in range(file.num_row_groups):
            rows = file.read_row_group(group, columns=INDEX_COLUMNS).to_pylist()
            chosen = [(i, r) for i, r in enumerate(rows) if r["split"] == split]
            refs += [RowRef(path, group, i, r["sample_id"], r["mesh_id"], r["subject"],
                            r["pose"], r["topology"], int(r["n_points"]), r["pose_family"],
                            r["contact_gap"], shape_family(r["group"], r["subject"]))
                     for i, r in chosen]
            ks.update(int(r["k"]) for _, r in chosen)
    if len(ks) > 1:
        raise ValueError(f"shards in {', '.join(map(str, folders))} mix KNN sizes "
                         f"k={sorted(ks)}; supervise them with one --k")
    return ShardIndex(tuple(refs), ks.pop() if ks else 0, scales or {})

