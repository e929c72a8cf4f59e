"""KNN point-pair sampling (KPS): the pairs the network learns L on, and their labels."""

from __future__ import annotations

from dataclasses import dataclass

import napf
import numpy as np
import scipy.sparse as sp

from datagen.geometry.cpus import usable_cpus


@dataclass(frozen=True)
class PairLabels:
    """For each point its k nearest other points, L at those pairs and the edge labels."""

    knn: np.ndarray
    L: np.ndarray
    W: np.ndarray


def knn_pairs(points: np.ndarray, k: int) -> np.ndarray:
    """Indices [n, k] of each point's k nearest other points, nearest first.

    napf (nanoflann with a compile-time dimension) answers these queries about 1.5x faster per
    thread than scipy's cKDTree on body-sized point sets, with exact float64 distances. A point
    never lists itself, even when duplicates share its position; every query is answered on
    its own, so the result depends only on the points, not on the number of threads.
    """
    n = len(points)
    if n <= k:
        raise ValueError(f"need more than k={k} points for KNN pairs, got {n}")
    points = np.ascontiguousarray(points, dtype=np.float64)
    threads = usable_cpus()
    _, neighbours = napf.KDT(points, nthread=threads).knn_search(points, k + 1, nthread=threads)
    knn = neighbours[:, 1:].astype(np.int32)
    # A point is its own nearest (distance 0) unless a duplicate shares its position; only
    # those rows need a search for the point itself.
    odd = np.flatnonzero(neighbours[:, 0] != np.arange(n))
    if len(odd):
        knn[odd] = drop_self(neighbours[odd], odd)
    return knn


def drop_self(neighbours: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Rows [m, k + 1] of neighbours of the given points without the point itself.

    Drops the point where the search returned it, otherwise the farthest of the k + 1.
    """
    m, k = neighbours.shape[0], neighbours.shape[1] - 1
    is_self = neighbours == points[:, None]
    drop = np.where(is_self.any(axis=1), is_self.argmax(axis=1), k)
    keep = np.ones_like(neighbours, dtype=bool)
    keep[np.arange(m), drop] = False
    return neighbours[keep].reshape(m, k)


def knn_values(L: sp.sparray | sp.spmatrix, knn: np.ndarray) -> np.ndarray:
    """L[i, knn[i, p]] for every KNN pair, as [n, k] (0 where L stores no entry).

    Looks the other way round: a CSR matrix holding each pair's flat position + 1 is sampled
    at L's stored entries, so scipy scans one k-long row per entry of L, instead of a binary
    search per pair, whose unpredictable branches made it 2-3x slower.
    """
    L = sp.csr_array(L)
    if not L.has_canonical_format:
        L = L.copy()
        L.sum_duplicates()
    n, k = knn.shape
    index = np.int32 if n * k < np.iinfo(np.int32).max else np.int64
    flat_position = np.arange(1, n * k + 1, dtype=index)
    row_starts = np.arange(0, n * k + 1, k, dtype=index)
    position = sp.csr_array((flat_position, knn.ravel(), row_starts), shape=(n, n))
    entry_rows = np.repeat(np.arange(n, dtype=index), np.diff(L.indptr))
    where = position[entry_rows, L.indices]
    found = np.flatnonzero(where)
    values = np.zeros(n * k, dtype=L.dtype)
    values[where[found] - 1] = L.data[found]
    return values.reshape(n, k)


def pair_labels(points: np.ndarray, L: sp.sparray | sp.spmatrix, k: int) -> PairLabels:
    """KNN pairs of the points with their L_ij and W_ij = [L_ij != 0] labels."""
    knn = knn_pairs(points, k)
    values = knn_values(L, knn)
    return PairLabels(knn, values, (values != 0).view(np.int8))
