"""Deformation handles: where they sit and where they go.

Handles are chosen by farthest point sampling (as in the paper's evaluation: 16 and 32 handles),
and their targets come from a second pose of the same subject: each handle is attached to the
closest point of the source surface (a face and barycentric coordinates) and carried to the
same face of the other pose's surface, which has the same triangles (vertex correspondence).
"""

from __future__ import annotations

import fpsample
import numpy as np
import trimesh
from scipy.spatial import cKDTree


def farthest_point_handles(points: np.ndarray, count: int, seed: int) -> np.ndarray:
    """Indices of `count` points spread by farthest point sampling.

    The first index is drawn from a numpy Generator seeded with `seed`; each next one is the
    point farthest from those already chosen (fpsample's exact FPS).

    Parameters
    ----------
    points : [n, 3] positions.
    count : number of handles, 1 <= count <= n.
    seed : seed of the first pick.

    Returns
    -------
    [count] distinct int64 indices into `points`.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be an [n, 3] array, got shape {points.shape}")
    if not 1 <= count <= len(points):
        raise ValueError(f"count must be between 1 and the number of points ({len(points)})")
    start = int(np.random.default_rng(seed).integers(len(points)))
    return np.asarray(fpsample.fps_sampling(points, count, start_idx=start), dtype=np.int64)


def closest_surface_points(surface_V: np.ndarray, surface_F: np.ndarray,
                           query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on a triangle surface for each query, as (face, barycentric coordinates).

    Returns
    -------
    face_ids : [m] index of the closest triangle.
    barycentric : [m, 3] coordinates of the closest point in that triangle (rows sum to 1).
    """
    mesh = trimesh.Trimesh(np.asarray(surface_V, dtype=np.float64), np.asarray(surface_F),
                           process=False)
    query = np.asarray(query, dtype=np.float64).reshape(-1, 3)
    closest, _, face_ids = trimesh.proximity.closest_point(mesh, query)
    barycentric = trimesh.triangles.points_to_barycentric(mesh.triangles[face_ids], closest)
    return np.asarray(face_ids, dtype=np.int64), barycentric


def transfer_points(face_ids: np.ndarray, barycentric: np.ndarray, other_V: np.ndarray,
                    surface_F: np.ndarray) -> np.ndarray:
    """Positions of (face, barycentric) surface points on another pose with the same faces.

    Returns
    -------
    [m, 3] points: sum_c barycentric[:, c] * other_V[surface_F[face_ids, c]].
    """
    corners = np.asarray(other_V, dtype=np.float64)[np.asarray(surface_F)[face_ids]]
    return np.einsum("mc,mcd->md", np.asarray(barycentric, dtype=np.float64), corners)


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


def handle_regions(vertices: np.ndarray, handle_points: np.ndarray, size: int) -> list[np.ndarray]:
    """Per handle, the `size` vertices held together at its weight: its own vertex (see
    `handle_vertices`) first, then the nearest vertices to its point that no handle took.

    Pinning a small region instead of one vertex keeps a handle's weight from vanishing when a
    predicted operator ties that one vertex to its neighbours by almost nothing. Regions are
    disjoint; a region is smaller than `size` only where there are not enough free vertices.
    """
    if size < 1:
        raise ValueError("a handle region holds at least one vertex")
    chosen = handle_vertices(vertices, handle_points)
    count = len(chosen)
    reach = min(len(vertices), size * count)
    _, near = cKDTree(vertices).query(handle_points, reach)
    near = np.asarray(near).reshape(count, reach)
    # Greedy in handle order, as `handle_vertices` (no library does this).
    taken = set(chosen.tolist())
    regions = []
    for k, row in enumerate(near):
        extra = []
        for v in row.tolist():
            if len(extra) == size - 1:
                break
            if v not in taken:
                extra.append(v)
                taken.add(v)
        regions.append(np.array([chosen[k], *extra], dtype=np.int64))
    return regions
