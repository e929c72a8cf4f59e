"""Weights on a reconstruction with floating debris: the parts no handle holds get zero rows
instead of failing the solve; points a handle barely reaches borrow weights, and a region pinned
at a handle keeps its weight where its own point is barely tied to the rest."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pipelines.deform.bbw import handle_part_weights


def _chain(n: int) -> sp.csr_matrix:
    """Graph Laplacian of a path of n vertices."""
    off = sp.diags([np.ones(n - 1), np.ones(n - 1)], [-1, 1])
    return (sp.diags(np.asarray(off.sum(axis=1)).ravel()) - off).tocsr()


def _path_with_a_hanging_vertex(tie: float) -> sp.csr_matrix:
    """A = L L + 1e-8 I of a path 0..19 whose vertex 20 hangs on vertex 5 by `tie`."""
    n = 21
    W = sp.lil_matrix((n, n))
    for i in range(19):
        W[i, i + 1] = W[i + 1, i] = 1.0
    W[20, 5] = W[5, 20] = tie
    W = W.tocsr()
    L = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    return (L @ L + 1e-8 * sp.eye(n)).tocsr()


def test_parts_without_a_handle_get_zero_weights() -> None:
    L = sp.block_diag([_chain(20), _chain(6)]).tocsr()
    A = (L @ L + 1e-8 * sp.eye(26)).tocsr()
    weights = handle_part_weights(A, np.array([0, 19]), workers=1)
    assert np.allclose(weights[:20].sum(axis=1), 1.0)
    assert np.array_equal(weights[20:], np.zeros((6, 2)))
    assert weights[0, 0] == 1.0 and weights[19, 1] == 1.0
    assert np.all(np.diff(weights[:20, 0]) <= 1e-9)


def test_a_vertex_no_weight_reaches_borrows_its_neighbours() -> None:
    """A learned L can leave a point's row all but empty: BBW then gives it zero weight from
    every handle, and it takes the weights of its nearest vertex in A's graph instead."""
    A = _path_with_a_hanging_vertex(1e-12)
    weights = handle_part_weights(A, np.array([0, 19]), workers=1)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    # A = L L couples vertex 20 to 5 and to 5's neighbours: one of them lends its row.
    assert any(np.array_equal(weights[20], weights[j]) for j in (4, 5, 6))
    assert np.allclose(weights[[0, 19]], np.eye(2))


def test_a_region_keeps_a_handle_on_a_barely_tied_point_moving_its_neighbours() -> None:
    """A path 0..19 whose vertex 20 hangs on vertex 5 by a tie of 1e-6 (what the learned L
    gave the dragged handle's point in issue 22's flaky browser test). A handle on vertex 20
    alone leaves vertex 5 to the other handle; pinned with 5 and 6, it keeps them."""
    A = _path_with_a_hanging_vertex(1e-6)
    handles = np.array([20, 19])
    alone = handle_part_weights(A, handles, workers=1)
    assert alone[5, 0] < 0.01
    pinned = handle_part_weights(A, handles, workers=1, regions=[np.array([20, 5, 6]),
                                                                 np.array([19])])
    np.testing.assert_array_equal(pinned[[20, 5, 6, 19]], [[1, 0], [1, 0], [1, 0], [0, 1]])
    assert pinned[4, 0] > 0.5 and np.all(np.diff(pinned[6:20, 0]) <= 1e-9)
