"""A sparse Cholesky factorization refactored with a new diagonal shift, at low cost.

An interior-point step factors the same sparsity pattern with a new diagonal, so the
fill-reducing ordering and supernodes are found once and a step costs one numeric
factorization. cvxopt's CHOLMOD binding, unlike cholespy, separates the two.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from cvxopt import cholmod, matrix, spmatrix


class ShiftedCholesky:
    """CHOLMOD factorizations of A + diag(d) for changing d, sharing one symbolic analysis."""

    def __init__(self, A: sp.csr_matrix) -> None:
        size = A.shape[0]
        index = np.arange(size)
        strict = sp.tril(A, k=-1, format="coo")
        self._diagonal = A.diagonal()
        # The lower triangle in CHOLMOD's column-major order with every diagonal entry stored
        # (first in its column), so a shift rewrites known positions of the value array.
        lower = sp.coo_matrix((np.concatenate([self._diagonal, strict.data]),
                               (np.concatenate([index, strict.row]),
                                np.concatenate([index, strict.col]))), shape=A.shape).tocsc()
        lower.sort_indices()
        self._diagonal_at = lower.indptr[:-1]
        self._values = matrix(lower.data)
        columns = np.repeat(index, np.diff(lower.indptr))
        self._lower = spmatrix(self._values, matrix(lower.indices.astype(np.int64), tc="i"),
                               matrix(columns.astype(np.int64), tc="i"), (size, size))
        self._symbolic = cholmod.symbolic(self._lower)

    def factor(self, shift: np.ndarray) -> None:
        """Factor A + diag(shift); ArithmeticError when it is not positive definite."""
        np.asarray(self._values)[self._diagonal_at, 0] = self._diagonal + shift
        self._lower.V = self._values
        cholmod.numeric(self._lower, self._symbolic)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """(A + diag(shift))^-1 rhs with the last factorization, for [n] or [n, k] rhs."""
        solution = matrix(np.array(rhs, dtype=np.float64, order="F"))
        cholmod.solve(self._symbolic, solution)
        return np.array(solution).reshape(np.shape(rhs))
