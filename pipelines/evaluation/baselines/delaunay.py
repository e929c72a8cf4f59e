"""A baseline on the evaluated points' own Delaunay tets: reconstruct a surface from the points,
keep the Delaunay tets it encloses, and take their cotangent Laplacian and lumped masses.

The reconstruction baselines (`reconstruction.py`) tetrahedralize the reconstructed surface
anew and carry the weights back to the points by interpolation; here the points are the tet
vertices, so only the inside test can be wrong. With the exact surface as the test, the
Delaunay tets of 6 anny validation clouds scored a Weight L1 of 0.116 (16 handles) against
0.43 for the learned L (results/families/README.md, "Session 11").
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, QhullError

from datagen.geometry import knn_pairs
from pipelines.evaluation.baselines import BaselineFailure, as_points
from pipelines.evaluation.baselines.pointcloud import graph_laplacian
from pipelines.evaluation.baselines.surfaces import reconstruct_surface

# A kNN graph joins the kept tets' separate parts at this fraction of L's mean diagonal, so
# that A has no part without a handle. Edges to a point that no kept tet reaches get L's full
# scale instead: joined that faintly, such a point's rows of A are about 1e-6 of the rest, and
# BBW's interior point stalls or leaves it without weight (a carving that dropped half of a
# box's tets failed so; at full scale its Weight L1 x100 was 1.9 at 6 handles).
GRAPH_WEIGHT = 1e-3
GRAPH_K = 8
# Tets with less than this fraction of the median volume are flat.
FLAT = 1e-6


@dataclass(frozen=True)
class DelaunayTets:
    """The non-flat Delaunay tets [m, 4] of a cloud and their face neighbours [m, 4] (-1 on
    the convex hull or where the neighbour was flat)."""

    tets: np.ndarray
    neighbours: np.ndarray


def delaunay_tets(points: np.ndarray) -> DelaunayTets:
    """Qhull's Delaunay tetrahedralization of `points` [n, 3] without its flat tets
    (cospherical points), whose cotangents are undefined."""
    points = as_points(points)
    try:
        triangulation = Delaunay(points)
    except QhullError as error:
        raise BaselineFailure("delaunay", f"no Delaunay tetrahedralization: {error}") from error
    tets = triangulation.simplices.astype(np.int64)
    volumes = np.abs(igl.volume(points, tets))
    keep = volumes > FLAT * np.median(volumes)
    # Qhull's neighbour -1 (the hull) reads the last slot, -1 like a dropped flat neighbour.
    new_index = np.full(len(tets) + 1, -1, dtype=np.int64)
    new_index[:-1][keep] = np.arange(keep.sum())
    return DelaunayTets(tets[keep], new_index[triangulation.neighbors[keep]])


def enclosed_delaunay_tets(points: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The Delaunay tets of `points` [n, 3] whose centroid the surface (V, F) encloses
    (generalized winding number above 1/2, so small holes in the surface do not matter), as
    [m, 4] vertex indices."""
    tets = delaunay_tets(points).tets
    centroids = as_points(points)[tets].mean(axis=1)
    inside = igl.winding_number(np.asarray(V, np.float64), np.asarray(F, np.int64), centroids)
    return tets[inside > 0.5]


def tet_laplacian(points: np.ndarray, tets: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Cotangent L (libigl's convention) and lumped mass diagonal of `tets` on all `points`,
    plus a kNN graph over all points: faint between points of the tets, at L's scale on the
    edges of points in no tet (they get the median mass), so that every point stays joined."""
    if len(tets) == 0:
        raise BaselineFailure("delaunay", "no Delaunay tet of the points is inside")
    L = sp.csr_matrix(igl.cotmatrix(points, tets))
    mass = igl.massmatrix(points, tets, igl.MASSMATRIX_TYPE_BARYCENTRIC).diagonal()
    n = len(points)
    knn = knn_pairs(points.astype(np.float32), min(GRAPH_K, n - 1))
    edges = sp.coo_matrix((np.ones(knn.size), (np.repeat(np.arange(n), knn.shape[1]),
                                                knn.ravel())), shape=(n, n))
    edges = sp.coo_matrix(edges.maximum(edges.T))
    unit = abs(L.diagonal()).mean() / abs(graph_laplacian(edges.tocsr()).diagonal()).mean()
    in_tets = np.bincount(tets.ravel(), minlength=n) > 0
    faint = in_tets[edges.row] & in_tets[edges.col]
    weights = unit * np.where(faint, GRAPH_WEIGHT, 1.0)
    graph = graph_laplacian(sp.csr_matrix((weights, (edges.row, edges.col)), shape=(n, n)))
    mass = np.where(mass > 0, mass, np.median(mass[mass > 0]))
    return (L + graph).tocsr(), np.asarray(mass, dtype=np.float64)


def surface_delaunay_laplacian(points: np.ndarray, method: str = "ball_pivoting", *,
                               fills_volume: bool = True) -> tuple[sp.csr_matrix, np.ndarray]:
    """(L, mass diagonal) of the points' Delaunay tets inside the surface that `method`
    (one of `surfaces.RECONSTRUCTIONS`) reconstructs from them."""
    points = as_points(points)
    V, F = reconstruct_surface(points, method, fills_volume=fills_volume)
    return tet_laplacian(points, enclosed_delaunay_tets(points, V, F))
