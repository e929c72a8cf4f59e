"""The evaluation split of a supervision shard folder, read through the `schemas` contract.

An index of the split's rows (where each lives, plus subject, pose and topology) is built once
from the small columns only; a shape's heavy columns (points, the full ground-truth L, masses,
surface) are read when that shape is evaluated, and another pose's surface only when it gives
a shape its target handle positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy import sparse

import schemas
from pipelines.data.stream import SPLITS, find_shards

KIND = "supervision"
INDEX_COLUMNS = ["sample_id", "mesh_id", "split", "subject", "pose", "topology", "n_points"]
SURFACE_COLUMNS = ["surface_vertices", "surface_faces", "center", "scale"]
SHAPE_COLUMNS = ["points", "mass", "L_rows", "L_cols", "L_vals", *SURFACE_COLUMNS]


@dataclass(frozen=True)
class RowRef:
    """Where one row of the split lives, and what identifies it."""

    path: Path
    group: int
    row: int
    sample_id: str
    mesh_id: str
    subject: str | None
    pose: str | None
    topology: str | None
    n_points: int


@dataclass(frozen=True)
class Surface:
    """A row's input surface in its own normalized frame: world = vertices * scale + center."""

    vertices: np.ndarray
    faces: np.ndarray
    center: np.ndarray
    scale: float

    def in_frame_of(self, other: Surface) -> np.ndarray:
        """These vertices expressed in `other`'s normalized frame (through world coordinates)."""
        world = self.vertices * self.scale + self.center
        return (world - other.center) / other.scale


@dataclass(frozen=True)
class EvalShape:
    """One evaluated shape: its points, ground-truth L (full, symmetric) and mass diagonal."""

    ref: RowRef
    points: np.ndarray
    L: sparse.csr_array
    mass: np.ndarray
    surface: Surface


def _list_array(table: pa.Table, name: str, width: int = 1) -> np.ndarray:
    """The first row's list column as a NumPy array ([m, width] for fixed-size lists)."""
    values = table.column(name).combine_chunks().values
    if pa.types.is_fixed_size_list(values.type):
        return values.flatten().to_numpy().reshape(-1, width)
    return values.to_numpy()


def _read_row(ref: RowRef, columns: list[str]) -> pa.Table:
    """One row of a shard (the row group is read with only `columns`)."""
    table = pq.ParquetFile(ref.path).read_row_group(ref.group, columns=columns)
    return table.slice(ref.row, 1)


def index_split(directory: Path, split: str = "test") -> list[RowRef]:
    """Every row of `split` in a `DATA/supervision` folder, after checking each shard's
    kind and version."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    refs = []
    for path in find_shards(directory):
        file = pq.ParquetFile(path)
        schemas.check_version(file.schema_arrow, KIND, where=str(path))
        for group in range(file.num_row_groups):
            rows = file.read_row_group(group, columns=INDEX_COLUMNS).to_pylist()
            refs += [
                RowRef(path, group, i, r["sample_id"], r["mesh_id"], r["subject"], r["pose"],
                       r["topology"], int(r["n_points"]))
                for i, r in enumerate(rows) if r["split"] == split
            ]
    return refs


def read_surface(ref: RowRef) -> Surface:
    """A row's normalized input surface and its normalization transform."""
    table = _read_row(ref, SURFACE_COLUMNS)
    return _surface(table)


def _surface(table: pa.Table) -> Surface:
    return Surface(
        vertices=_list_array(table, "surface_vertices", 3).astype(np.float64),
        faces=_list_array(table, "surface_faces", 3).astype(np.int64),
        center=np.asarray(table.column("center")[0].as_py(), dtype=np.float64),
        scale=float(table.column("scale")[0].as_py()),
    )


def full_laplacian(n: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray
                   ) -> sparse.csr_array:
    """The full symmetric L from its upper triangle (diagonal included) in COO form."""
    if len(rows) != len(cols) or len(rows) != len(vals):
        raise schemas.SchemaError("L_rows, L_cols and L_vals differ in length")
    if len(rows) and (np.any(rows > cols) or max(rows.max(), cols.max()) >= n):
        raise schemas.SchemaError("L COO entries are not an upper triangle over the points")
    off = rows != cols
    all_rows = np.concatenate([rows, cols[off]])
    all_cols = np.concatenate([cols, rows[off]])
    all_vals = np.concatenate([vals, vals[off]])
    return sparse.csr_array((all_vals, (all_rows, all_cols)), shape=(n, n))


def load_shape(ref: RowRef) -> EvalShape:
    """A row's points, ground-truth L and masses, and surface."""
    table = _read_row(ref, SHAPE_COLUMNS)
    points = _list_array(table, "points", 3).astype(np.float64)
    L = full_laplacian(
        len(points),
        _list_array(table, "L_rows").astype(np.int64),
        _list_array(table, "L_cols").astype(np.int64),
        _list_array(table, "L_vals").astype(np.float64),
    )
    mass = _list_array(table, "mass").astype(np.float64)
    if len(mass) != len(points) or np.any(mass <= 0):
        raise schemas.SchemaError(f"{ref.mesh_id}: mass must be one positive value per point")
    return EvalShape(ref, points, L, mass, _surface(table))


def other_poses(ref: RowRef, refs: list[RowRef]) -> list[RowRef]:
    """Rows in correspondence with `ref`: same subject and topology, another sample."""
    if ref.subject is None or ref.topology is None:
        return []
    return [
        other for other in refs
        if other.subject == ref.subject and other.topology == ref.topology
        and other.sample_id != ref.sample_id
    ]
