"""From per-pair predictions on k-nearest-neighbour pairs to sparse operators L and A.

The network predicts L_ij for each point i and each of its k nearest neighbours j, so a pair
{i, j} can be predicted twice (i in knn[j] and j in knn[i]) or once. Two rules make a symmetric L:

- "union" (the default here, a departure from the public code): keep a pair when either
  direction is predicted; its value is the mean of the available predictions (one or two).
  With ground-truth labels on anny bodies it scores Weight L1 0.10-0.24 at 16 handles where
  "mutual" scores 0.32-0.70: dropping one-way pairs removes real edges.
- "mutual" (the public code's rule): keep a pair only when both directions are predicted; its
  value is the mean of the two predictions.

A hard-sparsity threshold on the predicted edge weight can drop pairs the network deems
non-edges: soft W leaks weight across gaps between parts (small non-edge entries of 2% of the
mean |L| raised a perfect operator's Weight L1 from 0.26 to 0.70).

A forest floor guards against the opposite failure, a network whose edge weights saturate to
zero on every pair of some points: a network trained on bodies and creatures gave 91 points of
a dense patch of one validation body alpha < 1e-6 on all their pairs, which cuts them off in A
and fails BBW. Its phi there stays mostly positive (median 0.25, against 0.96 at the body's
other edges and -0.46 at its non-edges), so on a maximum spanning forest by edge weight a pair
whose alpha is below the floor takes L = floor * phi, and at least floor * 1% of the network's
typical edge phi: a point whose only links the network also calls non-edges by phi must still
be tied to something (a pair is on that forest with a low weight only when nothing better
connects its ends), and a tie of 1% of an edge already makes BBW give it its neighbour's weights.

The diagonal is minus the row's off-diagonal sum, so L has zero row sums (libigl's convention:
negative semi-definite when the off-diagonals are mostly positive).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import minimum_spanning_tree

RULES = ("mutual", "union")
# The least L of a lifted forest pair, as a fraction of the network's typical edge phi.
_LEAST_EDGE = 0.01


def assemble_laplacian(n: int, knn: np.ndarray, L_pairs: np.ndarray, rule: str = "union",
                       W_pairs: np.ndarray | None = None, edge_threshold: float = 0.0,
                       phi_pairs: np.ndarray | None = None,
                       forest_floor: float = 0.0) -> sp.csr_matrix:
    """Symmetric sparse L with zero row sums from predictions on KNN pairs.

    Parameters
    ----------
    n : number of points.
    knn : [n, k] int indices of each point's neighbours (no self, no repeats within a row).
    L_pairs : [n, k] predicted L_ij for those pairs.
    rule : "union" (this project's default) or "mutual" (the public code's); see the module
        docstring.
    W_pairs : [n, k] predicted edge weights alpha_ij in [0, 1]; needed for a threshold.
    edge_threshold : pairs whose mean predicted edge weight is below it are dropped (hard
        sparsity), except the pairs of a maximum spanning forest of the kept graph by edge
        weight, so that dropping never cuts a connected part off (BBW gives such a part no
        weight from handles outside it).
    phi_pairs : [n, k] predicted L at a full edge (L_pairs = W_pairs * phi_pairs); needed for
        a forest floor.
    forest_floor : on that spanning forest, pairs whose edge weight is below it take
        L = forest_floor * max(phi, 1% of the median phi at pairs weighted 0.5 or more), so that
        no point loses all its pairs (see the module docstring); 0 leaves L as predicted.

    Returns
    -------
    [n, n] CSR matrix.
    """
    knn = np.asarray(knn)
    L_pairs = np.asarray(L_pairs, dtype=np.float64)
    _check(n, knn, L_pairs, rule)
    if (edge_threshold > 0 or forest_floor > 0) and W_pairs is None:
        raise ValueError("an edge threshold or forest floor needs the edge weights W_pairs")
    if forest_floor > 0 and phi_pairs is None:
        raise ValueError("a forest floor needs the predicted phi_pairs")
    rows = np.repeat(np.arange(n, dtype=np.int64), knn.shape[1])
    cols = knn.astype(np.int64).ravel()
    low, high = np.minimum(rows, cols), np.maximum(rows, cols)
    keys, inverse, directions = np.unique(low * n + high, return_inverse=True,
                                          return_counts=True)

    def pair_mean(per_slot: np.ndarray) -> np.ndarray:
        """A per-slot prediction [n, k] averaged over the (one or two) slots of each pair."""
        flat = np.asarray(per_slot, np.float64).ravel()
        return np.bincount(inverse, weights=flat, minlength=len(keys)) / directions

    values = pair_mean(L_pairs)
    keep = directions == 2 if rule == "mutual" else directions >= 1
    i, j = keys // n, keys % n
    if edge_threshold > 0 or forest_floor > 0:
        weight = pair_mean(W_pairs)
        forest = _spanning_forest(n, keys, weight, keep)
        if forest_floor > 0:
            phi = pair_mean(phi_pairs)
            least = _LEAST_EDGE * _typical_edge(phi, weight)
            lifted = forest & (weight < forest_floor)
            values = np.where(lifted, forest_floor * np.maximum(phi, least), values)
        keep &= (weight >= edge_threshold) | forest
    i, j, values = i[keep], j[keep], values[keep]
    off = sp.coo_matrix((np.concatenate([values, values]),
                         (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    off = off.tocsr()
    return (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr()


def _typical_edge(phi: np.ndarray, weight: np.ndarray) -> float:
    """The median positive phi over pairs the network calls edges (weight >= 0.5); over every
    pair with a positive phi when there are none, and 1 when no phi is positive."""
    edges = phi[(weight >= 0.5) & (phi > 0)]
    if edges.size == 0:
        edges = phi[phi > 0]
    return float(np.median(edges)) if edges.size else 1.0


def _spanning_forest(n: int, keys: np.ndarray, weight: np.ndarray,
                     candidate: np.ndarray) -> np.ndarray:
    """Mask over the sorted pair keys (low * n + high) of the candidate pairs on a maximum
    spanning forest by edge weight: the most edge-like pairs that keep every connected part of
    the candidate graph connected."""
    # scipy finds minimum spanning trees and drops explicit zeros: weights 2 - w lie in [1, 2].
    graph = sp.coo_matrix((2.0 - weight[candidate], (keys[candidate] // n, keys[candidate] % n)),
                          shape=(n, n)).tocsr()
    forest = minimum_spanning_tree(graph).tocoo()
    on_forest = np.zeros(len(keys), dtype=bool)
    low, high = np.minimum(forest.row, forest.col), np.maximum(forest.row, forest.col)
    on_forest[np.searchsorted(keys, low.astype(np.int64) * n + high)] = True
    return on_forest


def energy_matrix(L: sp.spmatrix, inv_mass: np.ndarray, eps: float = 1e-8) -> sp.csr_matrix:
    """Biharmonic energy A = L M^-1 L + eps * d * I, with d the median positive diagonal of
    L M^-1 L.

    L M^-1 L is positive semi-definite (L symmetric, M^-1 positive); the small ridge makes it
    definite. eps is relative (to d) so it means the same whatever the scale of L and M. d is a
    median, not a mean, because a few outlying rows must not scale the ridge of all the others:
    a network that predicted M^-1 up to 6e4 times its median on 279 points of a body raised the
    mean diagonal 1e7-fold, and a ridge of 12% of a typical row screened every handle's weight
    to zero on the far points.
    """
    inv_mass = np.asarray(inv_mass, dtype=np.float64)
    n = L.shape[0]
    if L.shape != (n, n) or inv_mass.shape != (n,):
        raise ValueError(f"L must be [n, n] and inv_mass [n]; got {L.shape} and {inv_mass.shape}")
    if not np.all(inv_mass > 0):
        raise ValueError("inv_mass must be positive everywhere")
    if eps < 0:
        raise ValueError("eps must be non-negative")
    L = sp.csr_matrix(L, dtype=np.float64)
    energy = (L @ sp.diags(inv_mass) @ L).tocsr()
    diagonal = energy.diagonal()
    positive = diagonal[diagonal > 0]
    ridge = eps * (np.median(positive) if positive.size else 1.0)
    return (energy + ridge * sp.eye(n, format="csr")).tocsr()


def _check(n: int, knn: np.ndarray, L_pairs: np.ndarray, rule: str) -> None:
    """Validate shapes, indices and the rule name."""
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
    if knn.ndim != 2 or knn.shape[0] != n or L_pairs.shape != knn.shape:
        raise ValueError(f"knn and L_pairs must both be [n={n}, k]; got {knn.shape} and "
                         f"{L_pairs.shape}")
    if not np.issubdtype(knn.dtype, np.integer):
        raise ValueError("knn must hold integer indices")
    if knn.size and (knn.min() < 0 or knn.max() >= n):
        raise ValueError(f"knn indices must lie in [0, {n})")
    if np.any(knn == np.arange(n)[:, None]):
        raise ValueError("knn must not list a point as its own neighbour")
    ordered = np.sort(knn, axis=1)
    if np.any(ordered[:, 1:] == ordered[:, :-1]):
        raise ValueError("knn must not repeat a neighbour within a row")
