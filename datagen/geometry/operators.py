"""Ground-truth volume operators on a tet mesh (libigl) and the checks every sample must pass."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from datagen.geometry.errors import InputError
from datagen.geometry.tetwild import TetMesh, TetParams, signed_volumes, tetrahedralize


@dataclass(frozen=True)
class Operators:
    """Cotangent Laplacian L (CSR, sorted indices) and the barycentric mass diagonal."""

    L: sp.csr_matrix
    mass: np.ndarray


def volume_operators(vertices: np.ndarray, tets: np.ndarray) -> Operators:
    """L = cotmatrix(V, T) and the diagonal of M = massmatrix(V, T, barycentric)."""
    L = sp.csr_matrix(igl.cotmatrix(vertices, tets))
    L.sum_duplicates()
    L.sort_indices()
    mass = np.asarray(
        igl.massmatrix(vertices, tets, igl.MASSMATRIX_TYPE_BARYCENTRIC).diagonal(), np.float64
    )
    return Operators(L, mass)


def tet_operators(vertices: np.ndarray, faces: np.ndarray, params: TetParams, cache_dir: Path,
                  timeout: float = 600.0, threads: int = 0) -> tuple[TetMesh, Operators]:
    """Tetrahedralize a surface (see `tetrahedralize`) and compute its volume operators: the
    one path from a surface to ground-truth L and masses, for supervision and baselines alike."""
    tet = tetrahedralize(vertices, faces, params, cache_dir, timeout=timeout, threads=threads)
    return tet, volume_operators(tet.vertices, tet.tets)


def check_operators(ops: Operators, vertices: np.ndarray, tets: np.ndarray) -> None:
    """Raise InputError unless L is symmetric with zero row sums, masses are positive and
    finite, and every tet has positive volume."""
    L = ops.L
    scale = abs(L.diagonal()).max() if L.nnz else 0.0
    if not (np.isfinite(L.data).all() and scale > 0):
        raise InputError("operators", "cotangent Laplacian has non-finite or all-zero entries")
    asymmetry = abs(L - L.T).max() if L.nnz else 0.0
    if asymmetry > 1e-10 * scale:
        raise InputError("operators", f"L is not symmetric (max |L - L^T| = {asymmetry:.3g})")
    row_sum = np.abs(np.asarray(L.sum(axis=1))).max()
    if row_sum > 1e-8 * scale:
        raise InputError("operators", f"L rows do not sum to zero (max |sum| = {row_sum:.3g})")
    if not (np.isfinite(ops.mass).all() and (ops.mass > 0).all()):
        raise InputError("operators", "mass matrix has non-positive or non-finite entries")
    volumes = signed_volumes(vertices, tets)
    if not (volumes > 0).all():
        raise InputError(
            "operators", f"{int((volumes <= 0).sum())} tets have non-positive volume"
        )


def piece_labels(n_vertices: int, cells: np.ndarray) -> np.ndarray:
    """Connected piece of each of n vertices, the vertices of one cell (a tet, a face) being
    connected; vertices in no cell are pieces of their own."""
    cells = np.asarray(cells, dtype=np.int64)
    rows = np.repeat(cells[:, :1], cells.shape[1] - 1, axis=1).ravel()
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cells[:, 1:].ravel())),
                          shape=(n_vertices, n_vertices))
    return connected_components(graph, directed=False)[1]


def check_pieces(L: sp.spmatrix, surface_vertices: int, surface_faces: np.ndarray) -> None:
    """Raise InputError when the volume that L couples is in more pieces than the surface it
    was made from: fTetWild lost the volume joining them (seen on thin raised limbs of one-body
    multipeds, the pieces 0.03-0.17 apart in the unit-sphere frame), and a cut body has
    neither its own Laplacian nor its own weights."""
    solid = np.bincount(connected_components(sp.csr_matrix(L) != 0, directed=False)[1])
    used = np.unique(surface_faces)
    bodies = len(np.unique(piece_labels(surface_vertices, surface_faces)[used]))
    if len(solid) > bodies:
        raise InputError(
            "operators", f"the tet mesh is in {len(solid)} pieces where the surface has "
            f"{bodies} (the largest holds {solid.max() / solid.sum():.1%} of the tet vertices): "
            "fTetWild lost the volume that joins them (a thin or self-crossing part); try "
            "another --quality or thicken the part")


def negative_fraction(L: sp.csr_matrix) -> float:
    """Share of nonzero off-diagonal entries that are negative (obtuse dihedral angles)."""
    off = sp.triu(L, k=1).tocoo().data
    off = off[off != 0]
    return float((off < 0).mean()) if len(off) else 0.0
