"""Evaluation metrics of the paper: Weight L1 (x100), Chamfer and Hausdorff distances."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def weight_l1(w_gt: np.ndarray, w_pred: np.ndarray) -> float:
    """Weight L1 (x100): 100 * mean over points AND handles of |w_gt - w_pred|.

    That is 100 / (n h) * sum_i sum_k |w_gt[i, k] - w_pred[i, k]| for [n, h] weight matrices
    (a mean over handles, not a sum, so the value does not grow with the handle count).
    """
    w_gt = np.asarray(w_gt, dtype=np.float64)
    w_pred = np.asarray(w_pred, dtype=np.float64)
    if w_gt.shape != w_pred.shape or w_gt.ndim != 2 or w_gt.size == 0:
        raise ValueError(f"weights must be two non-empty [n, h] arrays of the same shape, got "
                         f"{w_gt.shape} and {w_pred.shape}")
    return float(100.0 * np.abs(w_gt - w_pred).mean())


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance, not squared.

    (mean_{p in a} min_{q in b} |p - q| + mean_{q in b} min_{p in a} |q - p|) / 2, with
    Euclidean distances |.|.
    """
    to_b, to_a = _directed_distances(a, b)
    return float((to_b.mean() + to_a.mean()) / 2.0)


def hausdorff_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Hausdorff distance, the larger of the two directed maxima.

    max(max_{p in a} min_{q in b} |p - q|, max_{q in b} min_{p in a} |q - p|), Euclidean.
    """
    to_b, to_a = _directed_distances(a, b)
    return float(max(to_b.max(), to_a.max()))


def _directed_distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour distances from each point of a to b, and from each point of b to a."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    for name, cloud in (("a", a), ("b", b)):
        if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) == 0:
            raise ValueError(f"{name} must be a non-empty [n, 3] point array, got {cloud.shape}")
    return cKDTree(b).query(a)[0], cKDTree(a).query(b)[0]
