"""The one index of a `DATA/supervision` folder that training and evaluation both read.

Indexing checks every shard's kind and version and reads only the small columns, so it is
cheap; the heavy columns of a row are read later, by whoever needs them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pyarrow.parquet as pq

import schemas
from schemas.conventions import check_split, label_scales

KIND = "supervision"
INDEX_COLUMNS = ["sample_id", "mesh_id", "split", "subject", "pose", "topology", "pose_family",
                 "contact_gap", "n_points", "k"]


@dataclass(frozen=True)
class RowRef:
    """Where one row lives (shard, row group, row within it), and what identifies it."""

    path: Path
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


@dataclass(frozen=True)
class RowGroup:
    """Rows of one split inside one Parquet row group."""

    path: Path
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
        grouped: dict[tuple[Path, int], list[int]] = {}
        for ref in self.refs:
            grouped.setdefault((ref.path, ref.group), []).append(ref.row)
        return tuple(RowGroup(path, group, tuple(rows)) for (path, group), rows in grouped.items())


def find_shards(directory: Path) -> list[Path]:
    """The Parquet shards of a `DATA/supervision` directory, in name order."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"shard directory {directory} does not exist")
    shards = sorted(directory.glob("*.parquet"))
    if not shards:
        raise ValueError(
            f"no supervision shards (*.parquet) in {directory}; run `datagen supervise` first"
        )
    return shards


def index_shards(directory: Path, split: str) -> ShardIndex:
    """Check every shard's contract and list the rows of `split`."""
    check_split(split)
    refs, ks, scales = [], set(), None
    for path in find_shards(directory):
        file = pq.ParquetFile(path)
        schemas.check_version(file.schema_arrow, KIND, where=str(path))
        scales = scales or label_scales(schemas.schema_metadata(file.schema_arrow),
                                        file.schema_arrow.names)
        for group in range(file.num_row_groups):
            rows = file.read_row_group(group, columns=INDEX_COLUMNS).to_pylist()
            chosen = [(i, r) for i, r in enumerate(rows) if r["split"] == split]
            refs += [RowRef(path, group, i, r["sample_id"], r["mesh_id"], r["subject"],
                            r["pose"], r["topology"], int(r["n_points"]), r["pose_family"],
                            r["contact_gap"]) for i, r in chosen]
            ks.update(int(r["k"]) for _, r in chosen)
    if len(ks) > 1:
        raise ValueError(f"shards in {directory} mix KNN sizes k={sorted(ks)}; use one datagen run")
    return ShardIndex(tuple(refs), ks.pop() if ks else 0, scales or {})

