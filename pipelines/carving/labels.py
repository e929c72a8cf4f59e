"""Ground truth for the carving classifier: which Delaunay tets lie inside the shape."""

from __future__ import annotations

import igl
import numpy as np


def inside_labels(points: np.ndarray, tets: np.ndarray, mesh_tets: np.ndarray) -> np.ndarray:
    """Whether each tet's centroid [m] lies inside the tet mesh `mesh_tets` on the same points
    (generalized winding number of its boundary above 1/2)."""
    faces = igl.boundary_facets(np.asarray(mesh_tets, dtype=np.int64))
    faces = faces[0] if isinstance(faces, tuple) else faces
    centroids = np.asarray(points, dtype=np.float64)[tets].mean(axis=1)
    return igl.winding_number(np.asarray(points, dtype=np.float64), faces, centroids) > 0.5
