"""KNN pair sampling and label lookup against brute force."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from datagen.geometry.pairs import knn_pairs, knn_values, pair_labels


def test_knn_matches_brute_force_and_skips_self() -> None:
    points = np.random.default_rng(0).normal(size=(300, 3))
    knn = knn_pairs(points, 8)
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(distances, np.inf)
    np.testing.assert_array_equal(knn, np.argsort(distances, axis=1)[:, :8])


def test_knn_never_lists_a_point_itself_among_duplicates() -> None:
    base = np.random.default_rng(1).normal(size=(50, 3))
    points = np.concatenate([base, base])
    knn = knn_pairs(points, 4)
    assert not (knn == np.arange(100)[:, None]).any()
    assert (knn[:50, 0] == np.arange(50) + 50).all()


def test_knn_needs_more_points_than_k() -> None:
    with pytest.raises(ValueError, match="more than k=8"):
        knn_pairs(np.zeros((8, 3)), 8)


def test_knn_puts_duplicates_first_and_drops_self_beyond_k_copies() -> None:
    # 6 copies of one point: with k = 4 the search may return any 5 of them, self or not.
    copies = np.zeros((6, 3))
    others = np.random.default_rng(4).normal(size=(40, 3)) + 10.0
    points = np.concatenate([copies, others])
    knn = knn_pairs(points, 4)
    assert not (knn == np.arange(len(points))[:, None]).any()
    assert (knn[:6] < 6).all()
    assert all(len(set(row)) == 4 for row in knn[:6].tolist())


def test_knn_does_not_depend_on_the_thread_count(monkeypatch: pytest.MonkeyPatch) -> None:
    points = np.round(np.random.default_rng(5).normal(size=(2000, 3)), 1)  # many exact ties
    many = knn_pairs(points, 16)
    monkeypatch.setattr("datagen.geometry.pairs.usable_cpus", lambda: 1)
    np.testing.assert_array_equal(knn_pairs(points, 16), many)


def test_knn_values_equal_scipy_indexing() -> None:
    rng = np.random.default_rng(2)
    L = sp.random(200, 200, density=0.05, random_state=3, format="csr")
    knn = np.stack([rng.choice(200, 12, replace=False) for _ in range(200)]).astype(np.int32)
    rows = np.repeat(np.arange(200), 12)
    expected = np.asarray(L[rows, knn.ravel()]).reshape(200, 12)
    np.testing.assert_array_equal(knn_values(L, knn), expected)
    np.testing.assert_array_equal(knn_values(sp.csr_array(L).tocsc(), knn), expected)


def test_knn_values_sum_duplicate_entries_of_a_non_canonical_matrix() -> None:
    L = sp.csr_matrix((np.array([1.0, 2.0, 5.0]), np.array([1, 1, 0]), np.array([0, 2, 3])),
                      shape=(2, 2))
    assert not L.has_canonical_format
    knn = np.array([[1], [0]], dtype=np.int32)
    np.testing.assert_array_equal(knn_values(L, knn), [[3.0], [5.0]])


def test_edge_labels_mark_nonzero_entries_including_negative_ones() -> None:
    points = np.arange(12, dtype=float)[:, None] * np.array([[1.0, 0, 0]])
    L = sp.diags([np.full(11, -0.5), np.full(11, 2.0)], [1, -1], shape=(12, 12), format="csr")
    labels = pair_labels(points, L, 2)
    assert labels.W[5].tolist() == [1, 1]
    assert sorted(labels.L[5].tolist()) == [-0.5, 2.0]
    assert labels.W.dtype == np.int8 and labels.knn.dtype == np.int32


def test_labels_match_the_reference_algorithm_on_a_tet_like_cloud() -> None:
    rng = np.random.default_rng(6)
    points = rng.uniform(size=(600, 3)) * np.array([1.0, 3.0, 0.5])
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(distances, np.inf)
    # A sparse symmetric L on the pairs closer than a radius, with some explicit zeros.
    close = np.triu(distances < 0.15, 1)
    i, j = np.nonzero(close)
    values = rng.normal(size=len(i)) * (rng.uniform(size=len(i)) > 0.1)
    L = sp.coo_matrix((np.r_[values, values], (np.r_[i, j], np.r_[j, i])), shape=(600, 600))
    labels = pair_labels(points, L.tocsr(), 10)
    expected = np.argsort(distances, axis=1, kind="stable")[:, :10]
    np.testing.assert_array_equal(labels.knn, expected)
    dense = L.toarray()
    np.testing.assert_array_equal(labels.L, np.take_along_axis(dense, expected, axis=1))
    np.testing.assert_array_equal(labels.W, labels.L != 0)
