"""The carved Laplacian: cotangent L and lumped masses of the Delaunay tets that the carving
classifier says lie inside."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pipelines.carving.classifier import CarvingNet, inside_probability
from pipelines.carving.features import tet_features
from pipelines.evaluation.baselines import as_points
from pipelines.evaluation.baselines.delaunay import delaunay_tets, tet_laplacian


def carved_tets(points: np.ndarray, model: CarvingNet) -> np.ndarray:
    """The Delaunay tets [m, 4] of `points` whose inside probability exceeds the model's
    threshold."""
    delaunay = delaunay_tets(points)
    probability = inside_probability(model, tet_features(points, delaunay))
    return delaunay.tets[probability > model.config.threshold]


def carved_laplacian(points: np.ndarray, model: CarvingNet) -> tuple[sp.csr_matrix, np.ndarray]:
    """(L, mass diagonal) of the carved tets on all of `points` (see `tet_laplacian`)."""
    points = as_points(points)
    return tet_laplacian(points, carved_tets(points, model))
