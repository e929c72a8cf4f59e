"""Point-cloud Laplacians on the input points: `nmlap` (robust-laplacian's nonmanifold
Laplacian), `pcd_laplace` (Belkin et al. 2009) and `knn_graph_laplacian`.

Each returns (L, mass diagonal) in libigl's sign convention (non-negative off-diagonals for
well-shaped neighbourhoods, negative diagonal, zero row sums); the evaluator turns them into BBW
weights with A = L M^-1 L.
"""

from __future__ import annotations

import numpy as np
import robust_laplacian
import scipy.sparse as sp
from scipy.spatial import Delaunay, QhullError, cKDTree

from pipelines.evaluation.baselines import BaselineFailure, as_points


def nmlap(points: np.ndarray, n_neighbors: int = 30) -> tuple[sp.csr_matrix, np.ndarray]:
    """robust-laplacian's nonmanifold point-cloud Laplacian (Sharp & Crane 2020).

    The library returns a positive semi-definite L (positive diagonal); it is negated here to
    libigl's convention. Returns (L, mass diagonal).
    """
    points = as_points(points)
    L, M = robust_laplacian.point_cloud_laplacian(points, mollify_factor=1e-5,
                                                  n_neighbors=n_neighbors)
    return (-sp.csr_matrix(L)).tocsr(), np.asarray(M.diagonal(), dtype=np.float64)


def pcd_laplace(points: np.ndarray, k: int = 10,
                t: float | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """Belkin, Sun & Wang 2009 point-cloud Laplace operator.

    For each point p: fit its tangent plane to the k nearest neighbours by PCA, triangulate the
    projected neighbourhood (Delaunay), give each neighbour q the area weight a_q (a third of the
    areas of its triangles), and set L_pq = a_q exp(-|p - q|^2 / 4t) / (4 pi t^2). The operator
    is symmetrized, (L + L^T) / 2, so that A = L M^-1 L is a valid energy; the mass of p is its
    own area weight. t defaults to the mean squared distance to the k-th neighbour.
    Returns (L, mass diagonal).
    """
    points = as_points(points)
    if not 3 <= k < len(points):
        raise ValueError(f"k must be between 3 and the number of points minus one ({k} given)")
    distances, neighbours = cKDTree(points).query(points, k + 1)
    if t is None:
        t = float(np.mean(distances[:, -1] ** 2))
    if not t > 0:
        raise BaselineFailure("pcd_laplace", "heat-kernel time t is not positive")
    rows, cols, vals = [], [], []
    mass = np.empty(len(points))
    for i, local in enumerate(neighbours):
        areas = _tangent_area_weights(points[local] - points[i])
        mass[i] = areas[0]
        offsets = points[local[1:]] - points[i]
        kernel = np.exp(-np.einsum("ij,ij->i", offsets, offsets) / (4 * t)) / (4 * np.pi * t * t)
        rows.append(np.full(k, i))
        cols.append(local[1:])
        vals.append(areas[1:] * kernel)
    if not np.all(mass > 0):
        raise BaselineFailure("pcd_laplace", "a point got zero area in its local triangulation")
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(len(points),) * 2).tocsr()
    return graph_laplacian((W + W.T) / 2), mass


def knn_graph_laplacian(points: np.ndarray, k: int = 10) -> tuple[sp.csr_matrix, np.ndarray]:
    """Symmetric k-nearest-neighbour graph Laplacian with heat-kernel weights.

    Edge {i, j} when j is among the k nearest of i or i among those of j, weight
    exp(-|p_i - p_j|^2 / s^2) with s the mean k-nearest-neighbour distance; unit masses.
    Returns (L, mass diagonal).
    """
    points = as_points(points)
    if not 1 <= k < len(points):
        raise ValueError(f"k must be between 1 and the number of points minus one ({k} given)")
    distances, neighbours = cKDTree(points).query(points, k + 1)
    scale = float(distances[:, 1:].mean())
    weights = np.exp(-(distances[:, 1:] / scale) ** 2)
    rows = np.repeat(np.arange(len(points)), k)
    W = sp.coo_matrix((weights.ravel(), (rows, neighbours[:, 1:].ravel())),
                      shape=(len(points),) * 2).tocsr()
    return graph_laplacian(W.maximum(W.T)), np.ones(len(points))


def graph_laplacian(W: sp.csr_matrix) -> sp.csr_matrix:
    """L = W - diag(W 1): libigl's sign convention, zero row sums."""
    return (W - sp.diags(np.asarray(W.sum(axis=1)).ravel())).tocsr()


def _tangent_area_weights(local: np.ndarray) -> np.ndarray:
    """Area weight of each point of a neighbourhood (centred on its first point) in the
    Delaunay triangulation of its projection onto the PCA tangent plane."""
    _, _, axes = np.linalg.svd(local - local.mean(axis=0), full_matrices=False)
    flat = local @ axes[:2].T
    try:
        triangles = Delaunay(flat, qhull_options="QJ").simplices
    except QhullError as err:
        raise BaselineFailure("pcd_laplace", f"local Delaunay failed: {err}") from err
    a, b, c = (flat[triangles[:, i]] for i in range(3))
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                        - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    return np.bincount(triangles.ravel(), weights=np.repeat(area / 3, 3), minlength=len(local))
