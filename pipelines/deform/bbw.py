"""Bounded biharmonic weights (BBW) for a given energy matrix A.

For each handle h, libigl's `bbw` solves

    min_w  1/2 w^T A w   s.t.  0 <= w <= 1,  w = 1 at h's vertex,  w = 0 at the other handles,

and the rows of the weight matrix are then divided by their sums (partition of unity by
normalization). libigl builds A = L M^-1 L from a tet mesh (cotangent L, barycentric mass M);
here A is given, so the same code serves ground-truth and predicted operators.

Method. Each handle's problem is a box-constrained convex QP on the non-handle vertices, solved
by a primal-dual interior-point method (Mehrotra predictor-corrector). Active-set methods, which
libigl uses, suit it badly: on tet meshes with slivers most of a weight's zero region is
degenerate (the weight and its multiplier vanish together), so each active-set round flips
thousands of bounds (measured on a 4k-vertex anny body: primal-dual active set cycles, projected
Newton needs 20-60 factorizations per handle, and libigl's rule -- fix the violated bounds,
free those with negative multipliers -- 17-51). On all free vertices the interior-point
iteration needs 15-20 steps, because the degenerate zeros only halve per step. Every step
factors A_FF + D for a diagonal D, one sparsity pattern, so CHOLMOD's symbolic analysis (fill-
reducing ordering, supernodes) runs once and a step costs one numeric factorization (through
cvxopt's CHOLMOD binding, which, unlike cholespy, separates the two) and a few solves:
Gondzio's centrality correctors reuse the factorization to lengthen the step (about a fifth fewer
steps on the body). Late in the iteration the weights converge linearly at a steady rate, so an
extrapolation of the last two iterates, not the iterate itself, is the answer and what the
stopping test watches (about a tenth fewer steps). After 8 steps the degenerate zeros show by
their decay; they are fixed at zero and the rest, the weight's support with a margin, is solved
again from that point, which converges in a few steps on a smaller matrix. That result is kept
only if the fixed zeros pass the full problem's optimality checks, one for a pulling gradient
and one for a missing smooth lobe of weight (else the support grows).
Handles are independent, so large problems are split over worker processes forked from the
caller, which share the analysed matrix copy-on-write.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from cvxopt import cholmod, matrix, spmatrix
from scipy.sparse.csgraph import connected_components

from datagen.geometry.cpus import usable_cpus

# Fraction of the way to the boundary of the box (or of the dual cone) a step may go.
_STEP_TO_BOUNDARY = 0.99
# The start keeps weights this far inside the box.
_START_MARGIN = 0.05
# Duals start at the positive part of the gradient plus this.
_START_DUAL = 1e-2
# Mehrotra's centering target, (mu_affine / mu)^3 mu, is capped at this fraction of mu.
_MAX_CENTERING = 0.1
# Gondzio correctors per step, the box they pull complementarity products into (as multiples
# of the centering target), and the least step gain (fraction of 1 - alpha) that keeps one.
_CORRECTORS = 2
_CENTRALITY_BOX = (0.1, 10.0)
_MIN_STEP_GAIN = 0.01
# A corrector aims at the trial step min(1, a * alpha + b) for (a, b) below.
_TRIAL_STEP = (1.5, 0.1)
# Below this many free vertices a solve takes less time than starting worker processes.
_PARALLEL_MIN_FREE = 500
# Support reduction: after this many steps on every free vertex, a weight that shrank below
# _DECAY times its previous value and is below _ZERO_CANDIDATE is taken for zero, unless it
# lies within _SUPPORT_MARGIN rings (of A's sparsity) of a weight that is not; the rest is
# solved again from that point. Where the zero vertices fail the optimality check, they grow
# by _REGROW rings, at most _SUPPORT_ROUNDS times; past that, or when the support would hold
# more than _MAX_SUPPORT_FRACTION of the vertices, the full iteration simply goes on.
_SCREEN_STEPS = 8
_DECAY = 0.75
_ZERO_CANDIDATE = 0.05
_SUPPORT_MARGIN = 3
_REGROW = 2
_SUPPORT_ROUNDS = 3
_MAX_SUPPORT_FRACTION = 0.9
# A zero weight is optimal when its gradient is above -_KKT_SLACK * tol * A_ii. The screened
# zeros that already fail that test with the rest of the zeros in place are suspects: the vertices
# within _SUSPECT_MARGIN rings of them stay in the support from the start.
_KKT_SLACK = 0.1
_SUSPECT_MARGIN = 3
# The convergence rate assumed by the extrapolation is capped at this (early steps are erratic).
_MAX_RATE = 0.8


class BBWConvergenceError(RuntimeError):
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
                max_iter: int = 100, workers: int | None = None) -> np.ndarray:
    """Bounded biharmonic weights with rows normalized to sum to one.

    Parameters
    ----------
    A : [n, n] sparse symmetric positive semi-definite energy (e.g. L M^-1 L + eps I), positive
        definite on the non-handle vertices.
    handles : [h] distinct vertex indices, one per handle.
    tol : convergence tolerance in weight units (see `solve_bbw`).
    max_iter : most interior-point steps per handle.
    workers : processes to spread the handles over (see `solve_bbw`).

    Returns
    -------
    [n, h] weights in [0, 1] with unit row sums; column k equals 1 at handles[k].
    """
    raw = solve_bbw(A, handles, tol=tol, max_iter=max_iter, workers=workers).weights
    sums = raw.sum(axis=1, keepdims=True)
    if np.any(sums <= 0):
        raise BBWConvergenceError("some vertices got zero weight from every handle; "
                                  "the energy matrix does not connect them to any handle")
    return raw / sums


def solve_bbw(A: sp.spmatrix, handles: np.ndarray, tol: float = 1e-5,
              max_iter: int = 100, workers: int | None = None) -> BBWSolution:
    """Solve libigl's per-handle BBW quadratic programs (no normalization).

    The iterates approach the solution geometrically, so each step extrapolates the last two
    to their limit. A handle has converged when that estimate changed by at most `tol` in the
    last step and the mean complementarity product is below tol^2; the remaining error is then
    of the order of tol (measured on three 4k-vertex anny bodies and on capsules: tol 1e-5
    leaves 4e-6 to 3.2e-5 raw from a 1e-9 solve). A weight fixed at zero by the support
    reduction is exactly zero, and stays there only if no energy gradient beyond 0.1 tol A_ii
    pulls it up and A^-1 of the pull on all fixed zeros adds at most tol to any of them.

    `workers` processes (forked, so not on Windows) solve the handles in parallel; None uses
    every CPU this process may run on when there are at least 500 free vertices and fork is
    available, and one process otherwise. The weights do not depend on it.

    Raises
    ------
    ValueError : malformed input, or A not positive definite on the free vertices.
    BBWConvergenceError : a handle did not converge within `max_iter` steps.
    """
    A, handles = _validated(A, handles, tol, max_iter, workers)
    n, count = A.shape[0], len(handles)
    free = np.setdiff1d(np.arange(n), handles)
    A_ff, coupling = _free_problem(A, handles, free)
    if workers is None:
        workers = _worker_count() if len(free) >= _PARALLEL_MIN_FREE else 1
    x, iterations, residual, converged = _solve_handles(A_ff, coupling, tol, max_iter,
                                                        min(workers, count))
    if not converged.all():
        handle = handles[np.flatnonzero(~converged)[0]]
        raise BBWConvergenceError(f"BBW for handle {handle} did not converge in {max_iter} "
                                  "interior-point steps; raise max_iter or tol")
    weights = np.zeros((n, count))
    weights[free] = x.T
    weights[handles, np.arange(count)] = 1.0
    return BBWSolution(weights=weights, iterations=iterations, residual=residual)


def _solve_handles(A_ff: sp.csr_matrix, coupling: np.ndarray, tol: float, max_iter: int,
                   workers: int) -> tuple[np.ndarray, ...]:
    """Interior-point solves of all handles, warm-started from the unconstrained solution.

    Returns per handle (rows of the first array): the free weights, steps taken, the weights'
    change in the last step and whether it converged.
    """
    energy = _ShiftedCholesky(A_ff)
    try:
        energy.factor(np.zeros(A_ff.shape[0]))
    except ArithmeticError as err:
        raise ValueError("A is not positive definite on the non-handle vertices: every "
                         "connected part of the shape needs a handle (or add eps * I to A)"
                         ) from err
    rings = sp.csr_matrix((np.ones(A_ff.nnz), A_ff.indices, A_ff.indptr), shape=A_ff.shape)
    problem = _Problem(A_ff, rings, coupling, energy.solve(-coupling), energy,
                       _ShiftedCholesky(A_ff), tol, max_iter)
    columns = range(coupling.shape[1])
    if workers > 1:
        # Forked workers inherit `problem` (CHOLMOD's analyses and the energy's factor
        # included) without pickling it.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                 initializer=_set_worker_problem,
                                 initargs=(problem,)) as pool:
            solved = list(pool.map(_solve_worker_handle, columns))
    else:
        solved = [_solve_handle(problem, col) for col in columns]
    weights, steps, change, converged = zip(*solved, strict=True)
    return np.array(weights), np.array(steps), np.array(change), np.array(converged)


@dataclass(frozen=True)
class _Problem:
    """What every handle's solve shares.

    Attributes
    ----------
    A : A_FF, scaled to unit mean diagonal.
    rings : A_FF's sparsity pattern (ones), to grow vertex sets by rings.
    coupling : [n_free, h] A_FH, one column per handle (the linear terms).
    start : [n_free, h] the unconstrained minimizers, -A_FF^-1 A_FH.
    energy : A_FF's own factorization (no shift), kept for the optimality checks.
    system : a second analysis of A_FF, refactored with each interior-point step's shift.
    tol, max_iter : as in `solve_bbw`.
    """

    A: sp.csr_matrix
    rings: sp.csr_matrix
    coupling: np.ndarray
    start: np.ndarray
    energy: _ShiftedCholesky
    system: _ShiftedCholesky
    tol: float
    max_iter: int


def _worker_count() -> int:
    """CPUs this process may run on, or 1 where worker processes cannot be forked."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    return usable_cpus()


_worker_problem: _Problem | None = None


def _set_worker_problem(problem: _Problem) -> None:
    """Worker-process initializer: keep the shared problem for `_solve_worker_handle`."""
    global _worker_problem
    _worker_problem = problem


def _solve_worker_handle(col: int) -> tuple[np.ndarray, int, float, bool]:
    """One handle's solve in a worker process."""
    return _solve_handle(_worker_problem, col)


def _solve_handle(problem: _Problem, col: int) -> tuple[np.ndarray, int, float, bool]:
    """One handle's solve.

    Returns the weights in the box, the interior-point steps taken (on every phase), how much
    the weights changed in the last step and whether the solve converged.
    """
    A, f = problem.A, problem.coupling[:, col]
    screened = _interior_point(A, f, _started(_start_point(A, f, problem.start[:, col])),
                               problem.system, problem.tol,
                               min(problem.max_iter, _SCREEN_STEPS))
    if screened.converged or screened.steps >= problem.max_iter:
        return screened.result()
    return _solve_on_support(problem, f, screened)


@dataclass(frozen=True)
class _Progress:
    """Where an interior-point run stands: point = (x, t, z, s), x before the last step, the
    extrapolated weights (in the box), the last step's size, how much the extrapolated
    weights changed in it, and the steps taken so far."""

    point: tuple[np.ndarray, ...]
    previous: np.ndarray
    estimate: np.ndarray
    moved: float
    change: float
    steps: int
    converged: bool

    def result(self) -> tuple[np.ndarray, int, float, bool]:
        """Extrapolated weights, steps, their last change, convergence."""
        return self.estimate, self.steps, self.change, self.converged


def _started(point: tuple[np.ndarray, ...], steps: int = 0) -> _Progress:
    """A run about to start from point, after `steps` steps spent elsewhere."""
    return _Progress(point, point[0], np.clip(point[0], 0.0, 1.0), np.inf, np.inf, steps,
                     False)


def _solve_on_support(problem: _Problem, f: np.ndarray,
                      screened: _Progress) -> tuple[np.ndarray, int, float, bool]:
    """Finish a handle on the vertices that may carry weight, with the rest fixed at zero.

    The slow part of the interior-point iteration is the weights that vanish together with
    their multipliers (degenerate zeros): they only halve per step. After the screening steps
    they are recognizable by that decay, and fixing them at zero leaves a smaller problem that
    converges in a few steps. The result is accepted only if the fixed zeros pass the full
    problem's optimality checks: no gradient pulls a weight up (`_wants_weight`) and no smooth
    lobe of weight is missing (`_under_a_lobe`); else the support grows around the failures.
    The gradient test also runs at the screened point, with the other zeros in place, and the
    zeros that already fail it keep their neighbourhood free from the start. Measured on two
    4k-vertex anny bodies, the two additions cut the largest error from 2.3e-4 and 8.8e-4 to
    8e-6 and 3.2e-5, at the same number of steps (8 + 6-12 on 34-80% of the vertices, against
    8 + 5-9 on 15-68% in up to three rounds without the suspects). A margin of 3 rings is the
    measured compromise: 2 let errors of 1.6e-4 through on the body, 4 makes the supports of
    point-cloud operators (90 entries per row of A) needlessly large.
    """
    A, rings, tol, max_iter = problem.A, problem.rings, problem.tol, problem.max_iter
    x = screened.point[0]
    keep = _grown(rings, ~((x < _DECAY * screened.previous) & (x < _ZERO_CANDIDATE)),
                  _SUPPORT_MARGIN)
    suspects = ~keep & _wants_weight(A, _cleaned_gradient(A, f, np.where(keep, x, 0.0), tol),
                                     tol)
    keep |= _grown(rings, suspects, _SUSPECT_MARGIN)
    steps = screened.steps
    for _ in range(_SUPPORT_ROUNDS):
        if keep.sum() > _MAX_SUPPORT_FRACTION * len(x) or steps >= max_iter:
            break
        support = np.flatnonzero(keep)
        A_ss = A[support][:, support].tocsr()
        run = _interior_point(A_ss, f[support],
                              _started(tuple(v[support] for v in screened.point), steps),
                              _ShiftedCholesky(A_ss), tol, max_iter)
        steps = run.steps
        if not run.converged:
            break
        weights = np.zeros(len(x))
        weights[support] = run.estimate
        gradient, zeros = _cleaned_gradient(A, f, weights, tol), ~keep
        wrong = (zeros & _wants_weight(A, gradient, tol)) | _under_a_lobe(
            problem.energy, gradient, zeros, tol)
        if not wrong.any():
            return weights, steps, run.change, True
        keep |= _grown(rings, wrong, _REGROW)
    # The full iteration goes on from the screened point (with the budget spent, it takes no
    # step and reports that point unconverged).
    return _interior_point(A, f, replace(screened, steps=steps), problem.system, tol,
                           max_iter).result()


def _grown(rings: sp.csr_matrix, mask: np.ndarray, count: int) -> np.ndarray:
    """The vertices within `count` rings of the masked ones in the sparsity graph."""
    for _ in range(count):
        mask = rings @ mask.astype(np.float64) > 0
    return mask


def _cleaned_gradient(A: sp.csr_matrix, f: np.ndarray, weights: np.ndarray,
                      tol: float) -> np.ndarray:
    """The energy's gradient at the weights with the values below tol set to zero (the raw
    interior-point values hide real violations of optimality behind their noise)."""
    return A @ np.where(weights < tol, 0.0, weights) + f


def _wants_weight(A: sp.csr_matrix, gradient: np.ndarray, tol: float) -> np.ndarray:
    """Vertices where raising the weight from zero would lower the energy: a negative
    gradient beyond the solver's noise."""
    return gradient < -_KKT_SLACK * tol * A.diagonal()


def _under_a_lobe(energy: _ShiftedCholesky, gradient: np.ndarray, zeros: np.ndarray,
                  tol: float) -> np.ndarray:
    """Fixed zeros that a smooth lobe of weight would cover: where A^-1, applied to the pull
    max(-gradient, 0) on the zeros, exceeds tol.

    A smooth lobe taken away leaves a gradient far below the solver's noise (the energy is
    nearly flat along smooth functions), so `_wants_weight` sees at most a vertex of it; A^-1
    amplifies the pull back to the lobe's size and extent, over-estimating it since it
    ignores the bounds (measured on a 4k-vertex anny body: 2e-2 for a lobe of 9e-4 that had
    left an error of 9e-4, and no vertex flagged on the other 15 handles).
    """
    pull = np.where(zeros, np.maximum(-gradient, 0.0), 0.0)
    if not pull.any():
        return np.zeros_like(zeros)
    return zeros & (energy.solve(pull) > tol)


def _start_point(A: sp.csr_matrix, f: np.ndarray,
                 start: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, t, z, s) inside the box and the dual cone, near the unconstrained solution."""
    x = np.clip(start, _START_MARGIN, 1.0 - _START_MARGIN)
    gradient = A @ x + f
    return (x, 1.0 - x, np.maximum(gradient, 0.0) + _START_DUAL,
            np.maximum(-gradient, 0.0) + _START_DUAL)


def _interior_point(A: sp.csr_matrix, f: np.ndarray, progress: _Progress,
                    system: _ShiftedCholesky, tol: float, max_steps: int) -> _Progress:
    """min 1/2 x^T A x + f^T x s.t. 0 <= x <= 1 by Mehrotra's predictor-corrector method
    with Gondzio's centrality correctors, going on from progress (`_started` for a new run)
    until it has taken max_steps in all.

    The primal slack t = 1 - x is kept as its own variable so that weights near 1 keep their
    precision. z and s are the multipliers of x >= 0 and t >= 0. `system` must factor
    A + diag(d).

    Near the solution the degenerate zeros shrink like sqrt(mu), so the iterates converge
    linearly at a steady rate r (0.35-0.45 measured). Each step therefore extrapolates
    x + (x - x_previous) r / (1 - r), with r the ratio of the last two step sizes, and the run
    stops when that estimate, not x, stops moving: 1-4 steps sooner than waiting for x (on a
    capsule, 10 instead of 14 steps for a handle, with the same error).
    """
    x, t, z, s = progress.point
    previous, estimate, moved, change = (progress.previous, progress.estimate, progress.moved,
                                         progress.change)
    mu, steps = _mean_complementarity(progress.point), progress.steps
    while steps < max_steps and not _converged(change, mu, tol):
        steps += 1
        point = (x, t, z, s)
        dual = A @ x + f - z + s
        system.factor(z / x + s / t)
        affine = _newton_direction(system, dual, point, x * z, t * s)
        mu_affine = _mean_complementarity(_stepped(point, affine, _step_length(point, affine)))
        target = min((mu_affine / mu) ** 3, _MAX_CENTERING) * mu
        dx, dz, ds = affine
        direction = _newton_direction(system, dual, point, x * z + dx * dz - target,
                                      t * s - dx * ds - target)
        direction, alpha = _centrality_correctors(system, point, direction, target)
        alpha = min(1.0, _STEP_TO_BOUNDARY * alpha)
        previous = x
        x, t, z, s = _stepped(point, direction, alpha)
        last, moved = moved, alpha * np.abs(direction[0]).max()
        rate = min(moved / last, _MAX_RATE) if last > 0 else 0.0
        extrapolated = np.clip(x + (x - previous) * (rate / (1.0 - rate)), 0.0, 1.0)
        change = np.abs(extrapolated - estimate).max()
        estimate = extrapolated
        mu = _mean_complementarity((x, t, z, s))
    return _Progress((x, t, z, s), previous, estimate, moved, change, steps,
                     _converged(change, mu, tol))


def _centrality_correctors(system: _ShiftedCholesky, point: tuple[np.ndarray, ...],
                           direction: tuple[np.ndarray, ...],
                           target: float) -> tuple[tuple[np.ndarray, ...], float]:
    """Gondzio's multiple centrality correctors: pull the complementarity products of a
    longer trial step into a box around the centering target, and keep each correction that
    lengthens the step. Costs one solve per corrector, not a factorization.

    Returns the direction and its largest step to the boundary.
    """
    alpha = _step_length(point, direction)
    low, high = _CENTRALITY_BOX[0] * target, _CENTRALITY_BOX[1] * target
    for _ in range(_CORRECTORS):
        if alpha >= 1.0:
            break
        trial = min(1.0, _TRIAL_STEP[0] * alpha + _TRIAL_STEP[1])
        x, t, z, s = _stepped(point, direction, trial)
        gz, gs = (np.maximum(np.clip(v, low, high) - v, -high) for v in (x * z, t * s))
        correction = _newton_direction(system, np.zeros_like(x), point, -gz, -gs)
        candidate = tuple(d + c for d, c in zip(direction, correction, strict=True))
        longer = _step_length(point, candidate)
        if longer < alpha + _MIN_STEP_GAIN * (1.0 - alpha):
            break
        direction, alpha = candidate, longer
    return direction, alpha


def _stepped(point: tuple[np.ndarray, ...], direction: tuple[np.ndarray, ...],
             alpha: float) -> tuple[np.ndarray, ...]:
    """(x, t, z, s) after a step alpha along (dx, dz, ds); the slack t moves by -dx."""
    x, t, z, s = point
    dx, dz, ds = direction
    return x + alpha * dx, t - alpha * dx, z + alpha * dz, s + alpha * ds


def _mean_complementarity(point: tuple[np.ndarray, ...]) -> float:
    """mu = (x^T z + t^T s) / 2n."""
    x, t, z, s = point
    return float(x @ z + t @ s) / (2 * len(x))


def _step_length(point: tuple[np.ndarray, ...], direction: tuple[np.ndarray, ...]) -> float:
    """The largest alpha <= 1 keeping x, t, z and s non-negative along the direction: one
    over the largest relative decrease -change / value (the point is strictly inside)."""
    x, t, z, s = point
    dx, dz, ds = direction
    fastest = max(-float((dx / x).min()), float((dx / t).max()), -float((dz / z).min()),
                  -float((ds / s).min()))
    return 1.0 if fastest <= 1.0 else 1.0 / fastest


def _converged(change: float, mu: float, tol: float) -> bool:
    """The last step changed no extrapolated weight by more than tol and complementarity is
    below tol^2."""
    return change <= tol and mu <= tol * tol


def _newton_direction(system: _ShiftedCholesky, dual: np.ndarray,
                      point: tuple[np.ndarray, ...], rz: np.ndarray,
                      rs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Step (dx, dz, ds) of the KKT system linearized at point = (x, t, z, s), with the
    complementarity residuals rz (of x z) and rs (of t s) to remove; the primal slack moves by
    -dx. The factorization of A + diag(z / x + s / t) must be current."""
    x, t, z, s = point
    dx = system.solve(-dual - rz / x + rs / t)
    return dx, -(rz + z * dx) / x, -(rs - s * dx) / t


class _ShiftedCholesky:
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


def _free_problem(A: sp.csr_matrix, handles: np.ndarray,
                  free: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """A_FF and the handle coupling A_FH, scaled so the mean diagonal is one.

    Scaling A does not change the minimizer; it makes the tolerances scale-free.
    """
    rows = A[free]
    A_ff = rows[:, free].tocsr()
    scale = A_ff.diagonal().mean()
    if not scale > 0:
        raise ValueError("A has no positive diagonal on the free vertices")
    coupling = rows[:, handles].toarray() / scale
    return (A_ff / scale).tocsr(), coupling
