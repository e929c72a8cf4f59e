"""Weights on a reconstruction with floating debris: the parts no handle holds get zero rows
instead of failing the solve."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pipelines.deform.bbw import handle_part_weights


def _chain(n: int) -> sp.csr_matrix:
    """Graph Laplacian of a path of n vertices."""
    off = sp.diags([np.ones(n - 1), np.ones(n - 1)], [-1, 1])
    return (sp.diags(np.asarray(off.sum(axis=1)).ravel()) - off).tocsr()


def test_parts_without_a_handle_get_zero_weights() -> None:
    L = sp.block_diag([_chain(20), _chain(6)]).tocsr()
    A = (L @ L + 1e-8 * sp.eye(26)).tocsr()
    weights = handle_part_weights(A, np.array([0, 19]), workers=1)
    assert np.allclose(weights[:20].sum(axis=1), 1.0)
    assert np.array_equal(weights[20:], np.zeros((6, 2)))
    assert weights[0, 0] == 1.0 and weights[19, 1] == 1.0
    assert np.all(np.diff(weights[:20, 0]) <= 1e-9)
