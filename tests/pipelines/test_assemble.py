"""Assembling L from KNN-pair predictions, and the energy A = L M^-1 L + eps I."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.inference.assemble import assemble_laplacian, energy_matrix

# Four points. Predicted both ways: {0,1} (0.2, 0.4), {0,2} (0.5, 0.9), {1,3} (1.0, 3.0).
# Predicted one way: {1,2} by 2 (0.7), {2,3} by 3 (0.6). Never: {0,3}.
KNN = np.array([[1, 2], [0, 3], [1, 0], [1, 2]])
PAIRS = np.array([[0.2, 0.5], [0.4, 1.0], [0.7, 0.9], [3.0, 0.6]])


def test_mutual_keeps_only_pairs_predicted_both_ways_with_their_mean() -> None:
    L = assemble_laplacian(4, KNN, PAIRS, rule="mutual").toarray()
    expected = np.zeros((4, 4))
    expected[0, 1] = expected[1, 0] = 0.3
    expected[1, 3] = expected[3, 1] = 2.0
    expected[0, 2] = expected[2, 0] = 0.7
    np.fill_diagonal(expected, -expected.sum(axis=1))
    np.testing.assert_allclose(L, expected)


def test_union_keeps_one_way_pairs_with_their_single_prediction() -> None:
    L = assemble_laplacian(4, KNN, PAIRS, rule="union").toarray()
    assert L[1, 2] == pytest.approx(0.7) and L[2, 1] == pytest.approx(0.7)
    assert L[2, 3] == pytest.approx(0.6) and L[3, 2] == pytest.approx(0.6)
    assert L[0, 1] == pytest.approx(0.3) and L[1, 3] == pytest.approx(2.0)
    assert L[0, 3] == 0


@pytest.mark.parametrize("rule", ["mutual", "union"])
def test_random_predictions_give_symmetric_zero_row_sum_operators(rule: str) -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3))
    order = np.argsort(((points[:, None] - points[None]) ** 2).sum(-1), axis=1)
    knn = order[:, 1:9]
    L = assemble_laplacian(200, knn, rng.uniform(-0.2, 1.0, size=knn.shape), rule=rule)
    assert abs(L - L.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    mutual = assemble_laplacian(200, knn, np.ones(knn.shape), rule="mutual")
    union = assemble_laplacian(200, knn, np.ones(knn.shape), rule="union")
    assert mutual.nnz < union.nnz


def test_rejects_self_pairs_repeats_and_unknown_rules() -> None:
    with pytest.raises(ValueError, match="own neighbour"):
        assemble_laplacian(2, np.array([[0], [0]]), np.ones((2, 1)))
    with pytest.raises(ValueError, match="repeat"):
        assemble_laplacian(3, np.array([[1, 1], [0, 2], [0, 1]]), np.ones((3, 2)))
    with pytest.raises(ValueError, match="rule"):
        assemble_laplacian(4, KNN, PAIRS, rule="max")


def test_energy_is_positive_definite_with_a_relative_ridge() -> None:
    L = assemble_laplacian(4, KNN, PAIRS, rule="union")
    inv_mass = np.array([1.0, 2.0, 0.5, 4.0])
    plain = (L @ np.diag(inv_mass) @ L.toarray())
    A = energy_matrix(L, inv_mass, eps=1e-3).toarray()
    np.testing.assert_allclose(A - plain, 1e-3 * np.median(np.diag(plain)) * np.eye(4),
                               atol=1e-12)
    assert np.linalg.eigvalsh(A).min() > 0
    scaled = energy_matrix(10 * L, inv_mass, eps=1e-3).toarray()
    np.testing.assert_allclose(scaled, 100 * A, rtol=1e-12)
    with pytest.raises(ValueError, match="positive"):
        energy_matrix(L, -inv_mass)


def test_a_few_outlying_masses_leave_the_ridge_of_the_other_rows_alone() -> None:
    rng = np.random.default_rng(3)
    points = rng.normal(size=(300, 3))
    knn = np.argsort(((points[:, None] - points[None]) ** 2).sum(-1), axis=1)[:, 1:9]
    L = assemble_laplacian(300, knn, np.ones(knn.shape))
    inv_mass = rng.uniform(0.5, 2.0, size=300)
    outlying = inv_mass.copy()
    outlying[:3] *= 1e5

    def ridge(m: np.ndarray) -> float:
        return float((energy_matrix(L, m, eps=1e-8) - energy_matrix(L, m, eps=0.0))
                     .diagonal().mean())

    assert ridge(outlying) < 1.5 * ridge(inv_mass)


def test_union_is_the_default_rule() -> None:
    union = assemble_laplacian(4, KNN, PAIRS, rule="union").toarray()
    np.testing.assert_array_equal(assemble_laplacian(4, KNN, PAIRS).toarray(), union)


def test_threshold_drops_non_edges_but_never_disconnects() -> None:
    # A chain 0-1-2-3-4 of sure edges (W = 0.9) plus long pairs {0,2}, {2,4} the network doubts
    # (W = 0.2), and a weak bridge {4,5} (W = 0.1) that is the only link to point 5.
    knn = np.array([[1, 2], [0, 2], [1, 3], [2, 4], [3, 5], [4, 3]])
    W = np.array([[0.9, 0.2], [0.9, 0.9], [0.9, 0.9], [0.9, 0.9], [0.9, 0.1], [0.1, 0.05]])
    L_pairs = np.ones(knn.shape)
    soft = assemble_laplacian(6, knn, L_pairs, W_pairs=W)
    hard = assemble_laplacian(6, knn, L_pairs, W_pairs=W, edge_threshold=0.5).toarray()
    assert soft[0, 2] != 0 and hard[0, 2] == 0       # a doubted pair is dropped
    assert hard[4, 5] != 0                            # the only link to point 5 stays
    assert hard[3, 5] == 0                            # a weaker second link does not
    assert all(hard[a, a + 1] != 0 for a in range(4))  # sure edges stay
    np.testing.assert_allclose(hard.sum(axis=1), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="edge weights"):
        assemble_laplacian(6, knn, L_pairs, edge_threshold=0.5)


def test_forest_floor_reconnects_points_whose_edge_weights_all_vanished() -> None:
    # A chain 0-1-2-3-4 of sure edges (W = 0.9, phi = 1). Point 5's pairs {4,5}, {3,5} have
    # W ~ 1e-7 though phi calls them edges; point 6's pairs {5,6}, {4,6} have W ~ 1e-7, phi < 0.
    knn = np.array([[1, 2], [0, 2], [1, 3], [2, 4], [3, 5], [4, 3], [5, 4]])
    W = np.array([[0.9, 0.2], [0.9, 0.9], [0.9, 0.9], [0.9, 0.9], [0.9, 1e-7], [1e-7, 1e-8],
                  [1e-7, 1e-8]])
    phi = np.array([[1.0, 0.5], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 2.0], [2.0, 1.5],
                    [-1.0, -0.5]])
    L_pairs = W * phi
    plain = assemble_laplacian(7, knn, L_pairs, W_pairs=W).toarray()
    floored = assemble_laplacian(7, knn, L_pairs, W_pairs=W, phi_pairs=phi,
                                 forest_floor=0.5).toarray()
    assert abs(plain[4, 5]) < 1e-6 and floored[4, 5] == pytest.approx(1.0)  # 0.5 * phi
    assert floored[3, 5] == plain[3, 5]                  # off the forest: as predicted
    assert abs(plain[5, 6]) < 1e-6                       # phi < 0: tied by 1% of an edge
    assert floored[5, 6] == pytest.approx(0.5 * 0.01 * 1.0)
    off_forest = np.ones((7, 7), dtype=bool)
    off_forest[[4, 5, 5, 6], [5, 4, 6, 5]] = False
    np.testing.assert_array_equal(floored[off_forest & ~np.eye(7, dtype=bool)],
                                  plain[off_forest & ~np.eye(7, dtype=bool)])
    np.testing.assert_allclose(floored.sum(axis=1), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="phi_pairs"):
        assemble_laplacian(7, knn, L_pairs, W_pairs=W, forest_floor=0.5)
