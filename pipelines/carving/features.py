"""The per-tet features the carving classifier reads.

Every feature is a ratio to the local point spacing, so a shape's scale does not matter.
"""

from __future__ import annotations

import igl
import numpy as np
from scipy.spatial import cKDTree

from pipelines.evaluation.baselines import BaselineFailure
from pipelines.evaluation.baselines.delaunay import DelaunayTets
from pipelines.evaluation.baselines.surfaces import oriented_normals, reconstruct_surface

# Neighbours that set a point's spacing and its boundary offset.
SPACING_NEIGHBOURS = 8
OFFSET_NEIGHBOURS = 16
EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
# The tet-own features that the face neighbours' aggregates repeat, by column.
_SHARED = (0, 5, 7, 10)
_OWN = 12
# Features per tet: its own, then mean, min and max of the shared ones over two rings.
N_FEATURES = _OWN + 2 * 3 * len(_SHARED)


def _circumradii(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Circumsphere radius of each tet; the centre c, relative to p_0, solves
    2 (p_k - p_0) . c = |p_k - p_0|^2."""
    corners = points[tets]
    edges = corners[:, 1:] - corners[:, :1]
    rhs = 0.5 * (edges ** 2).sum(axis=2)
    offset = np.linalg.solve(edges, rhs[..., None])[..., 0]
    return np.linalg.norm(offset, axis=1)


def _neighbour_aggregates(values: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """Mean, min and max of `values` [m, c] over each tet's face neighbours; a missing
    neighbour (hull) counts as the tet itself."""
    gathered = np.where((neighbours >= 0)[..., None], values[neighbours.clip(0)],
                        values[:, None, :])
    return np.concatenate([gathered.mean(axis=1), gathered.min(axis=1), gathered.max(axis=1)],
                          axis=1)


def tet_features(points: np.ndarray, delaunay: DelaunayTets) -> np.ndarray:
    """Per-tet features [m, N_FEATURES] (float32): the tet's own; the mean, min and max of four
    of them over its face neighbours; and the mean, min and max of those neighbour means over
    its face neighbours again (two rings of context).

    Own: log circumradius, longest and shortest edge, volume (to the local spacing), radius
    ratio, winding number of the ball-pivoting surface at the centroid, hull faces, the
    vertices' largest and mean boundary offset, the largest and mean reach of the centroid
    along the vertices' outward normals, and the centroid's distance to the nearest point.
    """
    points = np.asarray(points, dtype=np.float64)
    tets = delaunay.tets
    tree = cKDTree(points)
    distances, neighbours = tree.query(points, OFFSET_NEIGHBOURS + 1)
    spacing = distances[:, 1:SPACING_NEIGHBOURS + 1].mean(axis=1)
    offset = np.linalg.norm(points - points[neighbours[:, 1:]].mean(axis=1), axis=1) / spacing
    normals = oriented_normals(points, fills_volume=True)

    h = spacing[tets].mean(axis=1)
    corners = points[tets]
    centroids = corners.mean(axis=1)
    lengths = np.linalg.norm(corners[:, EDGES[:, 0]] - corners[:, EDGES[:, 1]], axis=2)
    radius = _circumradii(points, tets)
    volume = np.abs(igl.volume(points, tets))
    inradius = 3 * volume / _face_areas(corners).sum(axis=1)
    reach = np.einsum("mkd,mkd->mk", normals[tets], centroids[:, None] - corners) / h[:, None]
    winding = _ball_pivoting_winding(points, centroids)
    nearest = tree.query(centroids)[0] / h
    own = np.stack([
        np.log(radius / h), np.log(lengths.max(axis=1) / h), np.log(lengths.min(axis=1) / h),
        np.log(volume / h ** 3), 3 * inradius / radius, winding,
        (delaunay.neighbours < 0).sum(axis=1), offset[tets].max(axis=1),
        offset[tets].mean(axis=1), reach.max(axis=1), reach.mean(axis=1), nearest,
    ], axis=1)
    shared = own[:, _SHARED]
    ring1 = _neighbour_aggregates(shared, delaunay.neighbours)
    ring2 = _neighbour_aggregates(ring1[:, :len(_SHARED)], delaunay.neighbours)
    return np.concatenate([own, ring1, ring2], axis=1).astype(np.float32)


def _face_areas(corners: np.ndarray) -> np.ndarray:
    """Areas [m, 4] of each tet's four faces."""
    faces = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
    a, b, c = (corners[:, faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=2)


def _ball_pivoting_winding(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Generalized winding number at `queries` of the ball-pivoting surface of the points,
    clipped to [-0.5, 1.5]; 0.5 (undecided) everywhere when the reconstruction fails."""
    try:
        V, F = reconstruct_surface(points, "ball_pivoting", fills_volume=True)
    except BaselineFailure:
        return np.full(len(queries), 0.5)
    return np.clip(igl.winding_number(V, F, queries), -0.5, 1.5)
