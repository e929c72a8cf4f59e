"""The evaluation split of a supervision shard folder, read through the `schemas` contract.

An index of the split's rows (where each lives, plus subject, pose and topology) is built once
from the small columns only; a shape's heavy columns (points, the full ground-truth L, masses,
surface) are read when that shape is evaluated, and another pose's surface only when it gives
a shape its target handle positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
from scipy import sparse

import schemas
from pipelines.data.index import RowRef, open_shard
from schemas.conventions import full_laplacian

SURFACE_COLUMNS = ["surface_vertices", "surface_faces", "center", "scale"]
SHAPE_COLUMNS = ["points", "mass", "L_rows", "L_cols", "L_vals", *SURFACE_COLUMNS]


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
    """One evaluated shape: its points, ground-truth L (full, symmetric) and mass diagonal,
    input surface, and where its row lives. A points-only view holds nothing but the points."""

    ref: RowRef | None
    points: np.ndarray
    L: sparse.csr_array | None
    mass: np.ndarray | None
    surface: Surface | None

    def points_only(self) -> EvalShape:
        """The shape as the fair comparison's methods see it: its points and nothing else."""
        return EvalShape(None, self.points, None, None, None)


def _list_array(table: pa.Table, name: str, width: int = 1) -> np.ndarray:
    """The first row's list column as a NumPy array ([m, width] for fixed-size lists)."""
    values = table.column(name).combine_chunks().values
    if pa.types.is_fixed_size_list(values.type):
        return values.flatten().to_numpy().reshape(-1, width)
    return values.to_numpy()


def _read_row(ref: RowRef, columns: list[str]) -> pa.Table:
    """One row of a shard (the row group is read with only `columns`)."""
    table = open_shard(ref.path).read_row_group(ref.group, columns=columns)
    return table.slice(ref.row, 1)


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


@dataclass(frozen=True)
class StoredLabels:
    """A row's stored network targets: KNN pairs [n, k], L at them [n, k], inverse masses [n]
    (raw, as `datagen supervise` wrote them; BBW does not see their scales)."""

    knn: np.ndarray
    L: np.ndarray
    inv_mass: np.ndarray


def read_labels(ref: RowRef) -> StoredLabels:
    """The ground-truth labels of a row at its KNN pairs: what a perfect network predicts."""
    table = _read_row(ref, ["k", "knn", "L_knn", "inv_mass"])
    k = int(table.column("k")[0].as_py())
    return StoredLabels(_list_array(table, "knn").reshape(ref.n_points, k),
                      _list_array(table, "L_knn").astype(np.float64).reshape(ref.n_points, k),
                      _list_array(table, "inv_mass").astype(np.float64))


def other_poses(ref: RowRef, refs: list[RowRef]) -> list[RowRef]:
    """Rows in correspondence with `ref`: same subject and topology, another sample."""
    if ref.subject is None or ref.topology is None:
        return []
    return [
        other for other in refs
        if other.subject == ref.subject and other.topology == ref.topology
        and other.sample_id != ref.sample_id
    ]
