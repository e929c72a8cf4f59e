"""Bounded biharmonic weights (BBW) for a given energy matrix A.

For each handle h, libigl's `bbw` solves

    min_w  1/2 w^T A w   s.t.  0 <= w <= 1,  w = 1 at h's vertex,  w = 0 at the other handles,

and the rows of the weight matrix are then divided by their sums (partition of unity by
normalization). A handle may also pin a region of vertices instead of one (`regions`: 1 on all
of them in its problem, 0 in the others'). libigl builds A = L M^-1 L from a tet mesh
(cotangent L, barycentric mass M); here A is given, so the same code serves ground-truth and
predicted operators.

Method. Each handle's problem is a box-constrained convex QP on the non-handle vertices, solved
by a primal-dual interior-point method (`interior_point`) rather than libigl's active set: on
tet meshes with slivers most of a weight's zero region is degenerate (the weight and its
multiplier vanish together), so active-set rounds flip thousands of bounds. Every step factors
A_FF + D for a diagonal D, one sparsity pattern analysed once (`shifted_cholesky`). After a few
steps the degenerate zeros show by their decay; they are fixed at zero and the weight's support
is solved again, the result checked against the full problem's optimality conditions
(`bbw_support`). Handles are independent and may be spread over worker processes
(`bbw_workers`). The knobs are `BBWSettings`; tests/benchmarks/BBW.md has the measurements
behind the choices.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from datagen.geometry import usable_cpus
from pipelines.deform.bbw_settings import DEFAULT_SETTINGS, BBWSettings
from pipelines.deform.bbw_workers import solve_handles
from pipelines.errors import CommandError

__all__ = [
    "DEFAULT_SETTINGS",
    "BBWConvergenceError",
    "BBWSettings",
    "BBWSolution",
    "bbw_weights",
    "handle_part_weights",
    "solve_bbw",
]

class BBWConvergenceError(CommandError):
    """The interior-point iteration did not converge within its step budget."""


@dataclass(frozen=True)
class BBWSolution:
    """Raw (unnormalized) BBW weights and how the solver got there.

    Attributes
    ----------
    weights : [n, h] weights in [0, 1], one column per handle, before row normalization.
    iterations : [h] interior-point steps each handle needed.
    residual : [h] how much each handle's (extrapolated) weights changed in its last step
        (<= tol).
    """

    weights: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray


def bbw_weights(A: sp.spmatrix, handles: np.ndarray, tol: float = 1e-5,
                max_iter: int = 100, workers: int | None = None,
                settings: BBWSettings = DEFAULT_SETTINGS,
                regions: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Bounded biharmonic weights with rows normalized to sum to one.

    Parameters
    ----------
    A : [n, n] sparse symmetric positive semi-definite energy (e.g. L M^-1 L + eps I), positive
        definite on the non-handle vertices.
    handles : [h] distinct vertex indices, one per handle.
    tol : convergence tolerance in weight units (see `solve_bbw`).
    max_iter : most interior-point steps per handle.
    workers : processes to spread the handles over (see `solve_bbw`).
    settings : the solver's tuned knobs.
    regions : optional [h] disjoint vertex arrays, regions[k] holding handles[k]: the vertices
        pinned at handle k's weight (see `solve_bbw`).

    Returns
    -------
    [n, h] weights in [0, 1] with unit row sums; column k equals 1 at handles[k] (and on
    regions[k]).
    """
    raw = solve_bbw(A, handles, tol=tol, max_iter=max_iter, workers=workers,
                    settings=settings, regions=regions).weights
    sums = raw.sum(axis=1, keepdims=True)
    if np.any(sums <= 0):
        raise BBWConvergenceError("some vertices got zero weight from every handle; "
                                  "the energy matrix does not connect them to any handle")
    return raw / sums


def handle_part_weights(A: sp.spmatrix, handles: np.ndarray, tol: float = 1e-5,
                        max_iter: int = 100, workers: int | None = None,
                        regions: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Lenient `bbw_weights` for predicted operators on reconstructions.

    The connected parts of A that hold no handle (a reconstruction's floating debris, which no
    handle moves) get zero rows. A vertex that every handle's weight misses inside a part (a
    learned L can leave a point's row all but empty, so that A couples it to its neighbours by
    nothing above eps) takes the weights of the nearest vertex, in A's graph, that has some.
    `regions` are pinned as in `solve_bbw`, less their vertices outside their handle's part.
    """
    A = sp.csr_matrix(A)
    handles = np.asarray(handles)
    _, part = connected_components(A, directed=False)
    kept = np.isin(part, part[handles])
    ids = np.flatnonzero(kept)
    local = np.cumsum(kept) - 1
    kept_A = A[ids][:, ids]
    local_regions = None if regions is None else [
        local[np.asarray(region)[part[region] == part[handle]]]
        for handle, region in zip(handles, regions, strict=True)]
    raw = solve_bbw(kept_A, local[handles], tol=tol, max_iter=max_iter, workers=workers,
                    regions=local_regions).weights
    raw = _borrow_missing_weights(kept_A, raw)
    weights = np.zeros((A.shape[0], len(handles)))
    weights[ids] = raw / raw.sum(axis=1, keepdims=True)
    return weights


def _borrow_missing_weights(A: sp.csr_matrix, raw: np.ndarray) -> np.ndarray:
    """Raw weights where every row without weight copies the row of its nearest (fewest edges
    of A) row with weight; A is connected and the handles' rows have weight."""
    missing = raw.sum(axis=1) <= 0
    if not missing.any():
        return raw
    _, _, nearest = dijkstra(abs(A), directed=False, unweighted=True,
                             indices=np.flatnonzero(~missing), min_only=True,
                             return_predecessors=True)
    filled = raw.copy()
    filled[missing] = raw[nearest[missing]]
    return filled


def solve_bbw(A: sp.spmatrix, handles: np.ndarray, tol: float = 1e-5,
              max_iter: int = 100, workers: int | None = None,
              settings: BBWSettings = DEFAULT_SETTINGS,
              regions: Sequence[np.ndarray] | None = None) -> BBWSolution:
    """Solve libigl's per-handle BBW quadratic programs (no normalization).

    A handle has converged when the extrapolated weights changed by at most `tol` in the last
    step and the mean complementarity product is below tol^2; the remaining error is then of
    the order of tol. A weight fixed at zero by the support reduction is exactly zero, and
    stays there only if no energy gradient beyond kkt_slack * tol * A_ii pulls it up and A^-1
    of the pull on all fixed zeros adds at most tol to any of them.

    `workers` processes solve the handles in parallel; None uses every CPU this process may
    run on when there are at least `settings.parallel_min_free` free vertices, and one process
    otherwise. The weights do not depend on it.

    With `regions` ([h] disjoint vertex arrays, regions[k] holding handles[k]), every vertex
    of regions[k] is held at 1 in handle k's problem and at 0 in the others'.

    Raises
    ------
    ValueError : malformed input, or A not positive definite on the free vertices.
    BBWConvergenceError : a handle did not converge within `max_iter` steps.
    """
    A, handles = _validated(A, handles, tol, max_iter, workers)
    n, count = A.shape[0], len(handles)
    pinned, owner = _pinned(handles, regions, n)
    free = np.setdiff1d(np.arange(n), pinned)
    A_ff, coupling = free_problem(A, pinned, free, owner)
    if workers is None:
        workers = usable_cpus() if len(free) >= settings.parallel_min_free else 1
    x, iterations, residual, converged = solve_handles(A_ff, coupling, tol, max_iter,
                                                       min(workers, count), settings)
    if not converged.all():
        handle = handles[np.flatnonzero(~converged)[0]]
        raise BBWConvergenceError(f"BBW for handle {handle} did not converge in {max_iter} "
                                  "interior-point steps; raise max_iter or tol")
    weights = np.zeros((n, count))
    weights[free] = x.T
    weights[pinned, owner] = 1.0
    return BBWSolution(weights=weights, iterations=iterations, residual=residual)


def _validated(A: sp.spmatrix, handles: np.ndarray, tol: float, max_iter: int,
               workers: int | None) -> tuple[sp.csr_matrix, np.ndarray]:
    """Check the inputs and return A as CSR and the handles as an int64 array."""
    if not sp.issparse(A) or A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError("A must be a square scipy sparse matrix")
    handles = np.asarray(handles)
    if handles.ndim != 1 or handles.size == 0 or not np.issubdtype(handles.dtype, np.integer):
        raise ValueError("handles must be a non-empty 1-D array of vertex indices")
    n = A.shape[0]
    if handles.min() < 0 or handles.max() >= n:
        raise ValueError(f"handle indices must lie in [0, {n})")
    if np.unique(handles).size != handles.size:
        raise ValueError("handle indices must be distinct")
    if handles.size == n:
        raise ValueError("every vertex is a handle: nothing to solve")
    if not tol > 0 or max_iter < 1:
        raise ValueError("tol must be positive and max_iter at least 1")
    if workers is not None and workers < 1:
        raise ValueError("workers must be at least 1 (or None for every CPU)")
    A = sp.csr_matrix(A, dtype=np.float64)
    if abs(A - A.T).max() > 1e-10 * abs(A).max():
        raise ValueError("A must be symmetric")
    _, part = connected_components(A, directed=False)
    orphans = np.setdiff1d(part, part[handles])
    if orphans.size:
        raise ValueError(f"{orphans.size} connected part(s) of A contain no handle, so their "
                         f"weights are undetermined: put a handle on every part")
    return A, handles.astype(np.int64)


def _pinned(handles: np.ndarray, regions: Sequence[np.ndarray] | None,
            n: int) -> tuple[np.ndarray, np.ndarray]:
    """The pinned vertices and the handle each is pinned to (the handles alone without
    regions)."""
    if regions is None:
        return handles, np.arange(len(handles))
    if len(regions) != len(handles):
        raise ValueError(f"{len(regions)} regions for {len(handles)} handles")
    regions = [np.asarray(region, dtype=np.int64).ravel() for region in regions]
    pinned = np.concatenate(regions)
    owner = np.repeat(np.arange(len(handles)), [len(region) for region in regions])
    if pinned.min() < 0 or pinned.max() >= n:
        raise ValueError(f"region vertices must lie in [0, {n})")
    if np.unique(pinned).size != pinned.size:
        raise ValueError("handle regions must be disjoint")
    if not all(handle in region for handle, region in zip(handles, regions, strict=True)):
        raise ValueError("each region must hold its own handle")
    if pinned.size == n:
        raise ValueError("every vertex is pinned: nothing to solve")
    return pinned, owner


def free_problem(A: sp.csr_matrix, pinned: np.ndarray, free: np.ndarray,
                 owner: np.ndarray | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """A_FF and the handle coupling A_FP B, scaled so the mean diagonal is one; B [p, h] is
    one where pinned vertex p belongs to handle h (`owner`; without it, p is handle p).

    Scaling A does not change the minimizer; it makes the tolerances scale-free.
    """
    rows = A[free]
    A_ff = rows[:, free].tocsr()
    scale = A_ff.diagonal().mean()
    if not scale > 0:
        raise ValueError("A has no positive diagonal on the free vertices")
    coupling = rows[:, pinned].toarray()
    if owner is not None:
        coupling = coupling @ np.eye(owner.max() + 1)[owner]
    coupling = coupling / scale
    return (A_ff / scale).tocsr(), coupling
