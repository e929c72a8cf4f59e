"""Baselines of the paper's evaluation, computed from the same input points.

Two families:

- point-cloud Laplacians on the input points, turned into BBW weights with A = L M^-1 L:
  `nmlap` (robust-laplacian's nonmanifold Laplacian), `pcd_laplace` (Belkin et al. 2009) and
  `knn_graph_laplacian`;
- surface reconstruction -> fTetWild -> libigl cotangent/barycentric operators -> BBW on the tet
  mesh, with the weights carried back to the input points by barycentric interpolation in the
  tet that contains each point (or the nearest one): `reconstruct_tets` with method
  "poisson" or "ball_pivoting" (Open3D), "apss" (MeshLab's algebraic point set surfaces) or
  "marching_cubes" (scikit-image, on an implicit fitted to the oriented points), then
  `TetReconstruction.weights` per handle set. The reconstruction is given a surface sample of
  the shape (the evaluator passes the input mesh's vertices, unoriented: normals are estimated
  and oriented by Open3D as for any point cloud), since the evaluated points themselves fill the
  volume and a surface reconstructor cannot use interior points.

Laplacians follow libigl's sign convention (non-negative off-diagonals for well-shaped
neighbourhoods, negative diagonal, zero row sums); masses are returned as the diagonal vector.
A method that cannot produce weights raises `BaselineFailure` with the reason: the evaluator
counts failures, it never drops them.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass

import igl
import numpy as np
import open3d as o3d
import pymeshlab
import pytetwild
import robust_laplacian
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError, cKDTree
from skimage.measure import marching_cubes

from pipelines.deform.bbw import BBWConvergenceError, bbw_weights
from pipelines.inference.assemble import energy_matrix

RECONSTRUCTIONS = ("poisson", "ball_pivoting", "apss", "marching_cubes")
# Neighbours used to estimate and orient normals.
_NORMAL_NEIGHBOURS = 16
# Grid cells along the longest side for the implicit marching-cubes surface.
_GRID = 48
# MeshLab's APSS grid resolution: its implicit is undefined at grid nodes with no point within
# the filter radius, and at 48 cells it kept only a patch of a 13k-vertex body (at 200 all of
# it, in about 1 s).
_APSS_GRID = 200
# Candidate tets (nearest centroids) searched for the one containing a point.
_TET_CANDIDATES = 16
# fTetWild settings for the baselines' tet meshes: the fast preset measured in DEPENDENCIES.md
# (a coarse mesh is enough to carry weights back to the points).
_TETWILD = {"edge_length_fac": 0.07, "epsilon": 2e-3, "stop_energy": 20, "num_opt_iter": 20}


class BaselineFailure(RuntimeError):  # noqa: N818 (name fixed by the evaluator)
    """A baseline could not produce weights; `method` and `reason` say which and why."""

    def __init__(self, method: str, reason: str) -> None:
        super().__init__(f"{method}: {reason}")
        self.method = method
        self.reason = reason


def nmlap(points: np.ndarray, n_neighbors: int = 30) -> tuple[sp.csr_matrix, np.ndarray]:
    """robust-laplacian's nonmanifold point-cloud Laplacian (Sharp & Crane 2020).

    The library returns a positive semi-definite L (positive diagonal); it is negated here to
    libigl's convention. Returns (L, mass diagonal).
    """
    points = _points(points)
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
    points = _points(points)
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
    return _graph_laplacian((W + W.T) / 2), mass


def knn_graph_laplacian(points: np.ndarray, k: int = 10) -> tuple[sp.csr_matrix, np.ndarray]:
    """Symmetric k-nearest-neighbour graph Laplacian with heat-kernel weights.

    Edge {i, j} when j is among the k nearest of i or i among those of j, weight
    exp(-|p_i - p_j|^2 / s^2) with s the mean k-nearest-neighbour distance; unit masses.
    Returns (L, mass diagonal).
    """
    points = _points(points)
    if not 1 <= k < len(points):
        raise ValueError(f"k must be between 1 and the number of points minus one ({k} given)")
    distances, neighbours = cKDTree(points).query(points, k + 1)
    scale = float(distances[:, 1:].mean())
    weights = np.exp(-(distances[:, 1:] / scale) ** 2)
    rows = np.repeat(np.arange(len(points)), k)
    W = sp.coo_matrix((weights.ravel(), (rows, neighbours[:, 1:].ravel())),
                      shape=(len(points),) * 2).tocsr()
    return _graph_laplacian(W.maximum(W.T)), np.ones(len(points))


def laplacian_weights(method: str, L: sp.spmatrix, mass: np.ndarray, handles: np.ndarray,
                      eps: float = 1e-8) -> np.ndarray:
    """BBW weights on the points from a point-cloud Laplacian: A = L M^-1 L + eps.

    Raises BaselineFailure (named `method`) when the operator gives no solvable problem.
    """
    if not np.all(np.asarray(mass) > 0):
        raise BaselineFailure(method, "the operator has non-positive masses")
    try:
        return bbw_weights(energy_matrix(L, 1.0 / np.asarray(mass), eps), handles)
    except (ValueError, BBWConvergenceError) as err:
        raise BaselineFailure(method, f"BBW failed on its operator: {err}") from err


@dataclass(frozen=True)
class TetReconstruction:
    """A reconstruction baseline's tet mesh, its energy, and where the input points lie in it.

    Built once per shape by `reconstruct_tets`; `weights` then solves BBW for any handle set.

    Attributes
    ----------
    method : the reconstruction's name (for failures).
    points : [n, 3] input points the weights are wanted on.
    vertices, tets : the fTetWild mesh, [m, 3] and [t, 4], every vertex used by a tet.
    energy : [m, m] A = L M^-1 L + eps from libigl's cotangent L and barycentric masses.
    component : [m] connected-component label of each vertex (vertices sharing a tet connect).
    point_tets, point_bary : each point's containing (or nearest) tet and its barycentric
        coordinates there (see `tet_interpolation`).
    """

    method: str
    points: np.ndarray
    vertices: np.ndarray
    tets: np.ndarray
    energy: sp.csr_matrix
    component: np.ndarray
    point_tets: np.ndarray
    point_bary: np.ndarray

    def weights(self, handles: np.ndarray, tol: float = 1e-5, max_iter: int = 100,
                workers: int | None = None) -> np.ndarray:
        """BBW weights [n, h] on the input points for handles given as point indices.

        Each handle becomes its nearest tet vertex (see `handle_vertices`). Only the connected
        components of the tet mesh that hold a handle are solved (floating debris of the
        reconstruction has no handle and no weights); a point whose tet lies in a dropped
        component is interpolated in the nearest tet of a kept one. Rows sum to one.
        """
        handles = np.asarray(handles, dtype=np.int64)
        if len(handles) > len(self.vertices):
            raise BaselineFailure(self.method, f"the tet mesh has {len(self.vertices)} vertices, "
                                               f"fewer than the {len(handles)} handles")
        chosen = handle_vertices(self.vertices, self.points[handles])
        kept = np.isin(self.component, self.component[chosen])
        kept_ids = np.flatnonzero(kept)
        local = np.cumsum(kept) - 1
        try:
            kept_weights = bbw_weights(self.energy[kept_ids][:, kept_ids], local[chosen], tol,
                                       max_iter, workers)
        except (ValueError, BBWConvergenceError) as err:
            raise BaselineFailure(self.method, f"BBW failed on its tet mesh: {err}") from err
        vertex_weights = np.zeros((len(self.vertices), len(handles)))
        vertex_weights[kept_ids] = kept_weights
        tet_ids, bary = self._kept_interpolation(kept[self.tets[:, 0]])
        weights = np.einsum("nc,nch->nh", bary, vertex_weights[self.tets[tet_ids]])
        return weights / weights.sum(axis=1, keepdims=True)

    def _kept_interpolation(self, kept_tet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each point's tet and barycentric coordinates, re-found among the kept tets for the
        points whose tet was dropped."""
        moved = ~kept_tet[self.point_tets]
        if not moved.any():
            return self.point_tets, self.point_bary
        kept_ids = np.flatnonzero(kept_tet)
        found, bary = tet_interpolation(self.points[moved], self.vertices,
                                        self.tets[kept_ids])
        tet_ids, all_bary = self.point_tets.copy(), self.point_bary.copy()
        tet_ids[moved], all_bary[moved] = kept_ids[found], bary
        return tet_ids, all_bary


def reconstruct_tets(points: np.ndarray, surface_points: np.ndarray, method: str,
                     eps: float = 1e-8) -> TetReconstruction:
    """Reconstruct a surface from `surface_points`, tetrahedralize it, and locate `points`.

    Parameters
    ----------
    points : [n, 3] points the weights are wanted on (they may fill the volume).
    surface_points : [s, 3] a sample of the shape's surface, unoriented; the reconstruction's
        input (see `reconstruct_surface`).
    method : one of `RECONSTRUCTIONS`.
    eps : relative ridge of A (see `energy_matrix`).
    """
    points = _points(points)
    V, F = reconstruct_surface(surface_points, method)
    tet_V, tet_T = _tetrahedralize(method, V, F)
    L = igl.cotmatrix(tet_V, tet_T)
    mass = igl.massmatrix(tet_V, tet_T, igl.MASSMATRIX_TYPE_BARYCENTRIC).diagonal()
    if not np.all(mass > 0):
        raise BaselineFailure(method, "the tet mesh has non-positive masses")
    tet_ids, bary = tet_interpolation(points, tet_V, tet_T)
    return TetReconstruction(method, points, tet_V, tet_T, energy_matrix(L, 1.0 / mass, eps),
                             _tet_components(len(tet_V), tet_T), tet_ids, bary)


def handle_vertices(vertices: np.ndarray, handle_points: np.ndarray) -> np.ndarray:
    """Distinct vertex per handle: the nearest one, or for a handle whose nearest vertex an
    earlier handle already took, the nearest vertex not yet taken.

    Handles are taken in order, so the earlier of two colliding handles keeps the vertex.
    Requires no more handles than vertices.
    """
    count = len(handle_points)
    _, near = cKDTree(vertices).query(handle_points, count)
    near = np.asarray(near).reshape(count, count)
    # A greedy first-free pick in handle order (no library does this): among a handle's
    # `count` nearest vertices at most count - 1 are taken, so one is always free.
    taken: set[int] = set()
    chosen = np.empty(count, dtype=np.int64)
    for k, row in enumerate(near):
        chosen[k] = next(int(v) for v in row if int(v) not in taken)
        taken.add(int(chosen[k]))
    return chosen


def reconstruct_surface(points: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Triangle surface (V, F) from points with estimated, consistently oriented normals.

    - "poisson": Open3D screened Poisson (depth 7), cropped to the points' bounding box.
    - "ball_pivoting": Open3D ball pivoting with radii 1.5, 3 and 6 mean neighbour spacings.
    - "apss": MeshLab's algebraic point set surfaces, marched on a grid.
    - "marching_cubes": scikit-image marching cubes of the signed distance to the nearest
      oriented point, its sign (and, near the points, its value) from Hoppe et al. 1992's
      tangent-plane distance n_j . (x - p_j).
    """
    if method not in RECONSTRUCTIONS:
        raise ValueError(f"method must be one of {RECONSTRUCTIONS}, got {method!r}")
    points = _points(points)
    normals = _oriented_normals(points)
    build: dict[str, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]] = {
        "poisson": _poisson, "ball_pivoting": _ball_pivoting, "apss": _apss,
        "marching_cubes": _implicit_marching_cubes,
    }
    V, F = build[method](points, normals)
    if len(F) == 0:
        raise BaselineFailure(method, "the reconstruction produced no triangles")
    return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)


def tet_interpolation(points: np.ndarray, tet_V: np.ndarray,
                      tet_T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Containing tet and barycentric coordinates of each point.

    Among the tets with the nearest centroids, the one whose smallest barycentric coordinate is
    largest is taken (it contains the point when that coordinate is >= 0); for points outside the
    mesh the coordinates are clipped at zero and renormalized.

    Returns
    -------
    tet_ids : [n]; barycentric : [n, 4], non-negative, rows summing to 1.
    """
    corners = tet_V[tet_T]
    count = min(_TET_CANDIDATES, len(tet_T))
    _, candidates = cKDTree(corners.mean(axis=1)).query(points, count)
    candidates = candidates.reshape(len(points), count)
    local = corners[candidates]
    edges = np.transpose(local[:, :, 1:] - local[:, :, :1], (0, 1, 3, 2))
    offsets = points[:, None, :] - local[:, :, 0]
    det = np.linalg.det(edges)
    safe = np.abs(det) > 1e-30
    coords = np.zeros(offsets.shape)
    coords[safe] = np.linalg.solve(edges[safe], offsets[safe][..., None])[..., 0]
    full = np.concatenate([1 - coords.sum(axis=2, keepdims=True), coords], axis=2)
    score = np.where(safe, full.min(axis=2), -np.inf)
    best = score.argmax(axis=1)
    rows = np.arange(len(points))
    barycentric = np.clip(full[rows, best], 0.0, None)
    return candidates[rows, best], barycentric / barycentric.sum(axis=1, keepdims=True)


def _points(points: np.ndarray) -> np.ndarray:
    """Points as a float64 [n, 3] array with n >= 4."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise ValueError(f"points must be an [n, 3] array with n >= 4, got {points.shape}")
    return points


def _graph_laplacian(W: sp.csr_matrix) -> sp.csr_matrix:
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


def _oriented_normals(points: np.ndarray) -> np.ndarray:
    """PCA normals, propagated to a consistent orientation, flipped to point mostly outward."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(_NORMAL_NEIGHBOURS))
    cloud.orient_normals_consistent_tangent_plane(_NORMAL_NEIGHBOURS)
    normals = np.asarray(cloud.normals)
    outward = np.einsum("ij,ij->i", normals, points - points.mean(axis=0)).sum()
    return normals if outward >= 0 else -normals


def _open3d_cloud(points: np.ndarray, normals: np.ndarray) -> o3d.geometry.PointCloud:
    """An Open3D point cloud with the given normals."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    return cloud


def _open3d_arrays(mesh: o3d.geometry.TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of an Open3D mesh."""
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def _poisson(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface, cropped to the (slightly enlarged) points' bounding box."""
    cloud = _open3d_cloud(points, normals)
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(cloud, depth=7)
    box = cloud.get_axis_aligned_bounding_box()
    return _open3d_arrays(mesh.crop(box.scale(1.05, box.get_center())))


def _ball_pivoting(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ball-pivoting surface with radii from the mean neighbour spacing."""
    spacing = float(cKDTree(points).query(points, 2)[0][:, 1].mean())
    radii = o3d.utility.DoubleVector([1.5 * spacing, 3 * spacing, 6 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        _open3d_cloud(points, normals), radii)
    return _open3d_arrays(mesh)


def _apss(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MeshLab's APSS implicit surface, extracted by its marching cubes."""
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=points, v_normals_matrix=normals))
    meshes.generate_marching_cubes_apss(resolution=_APSS_GRID)
    surface = meshes.current_mesh()
    return surface.vertex_matrix(), surface.face_matrix()


def _implicit_marching_cubes(points: np.ndarray,
                             normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of the signed distance to the nearest oriented point."""
    low, high = points.min(axis=0), points.max(axis=0)
    pad = 0.1 * (high - low).max()
    step = (high - low + 2 * pad).max() / _GRID
    axes = [np.arange(low[d] - pad, high[d] + pad + step, step) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    distance, nearest = cKDTree(points).query(grid)
    plane = np.einsum("ij,ij->i", normals[nearest], grid - points[nearest])
    field = np.where(distance < 2 * step, plane, np.sign(plane) * distance)
    shape = tuple(len(a) for a in axes)
    try:
        V, F, _, _ = marching_cubes(field.reshape(shape), level=0.0, spacing=(step,) * 3)
    except (ValueError, RuntimeError) as err:
        raise BaselineFailure("marching_cubes", f"no zero level set: {err}") from err
    return V + np.array([a[0] for a in axes]), F


def _tetrahedralize(method: str, V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """fTetWild tet mesh of a (possibly open) surface, run in a scratch directory because
    pytetwild writes files into the current one."""
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)
        try:
            tet_V, tet_T = pytetwild.tetrahedralize(V, F.astype(np.int32), **_TETWILD)
        except (RuntimeError, ValueError) as err:
            raise BaselineFailure(method, f"fTetWild failed: {err}") from err
        finally:
            os.chdir(here)
    if len(tet_T) == 0:
        raise BaselineFailure(method, "fTetWild produced no tetrahedra")
    used, tet_T = np.unique(np.asarray(tet_T, dtype=np.int64), return_inverse=True)
    return np.asarray(tet_V, dtype=np.float64)[used], tet_T.reshape(-1, 4)


def _tet_components(n: int, tets: np.ndarray) -> np.ndarray:
    """Connected-component label of each of n vertices, vertices of one tet being connected."""
    rows = np.repeat(tets[:, :1], 3, axis=1).ravel()
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, tets[:, 1:].ravel())), shape=(n, n))
    return connected_components(graph, directed=False)[1]
