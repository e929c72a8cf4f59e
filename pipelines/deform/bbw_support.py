"""One handle's BBW solve: screening steps, then a solve on the weight's support.

The slow part of the interior-point iteration is the weights that vanish together with their
multipliers (degenerate zeros, common on sliver-rich tet meshes): they only halve per step.
After the screening steps they are recognizable by that decay; fixing them at zero leaves a
smaller problem that converges in a few steps. The result is kept only if the fixed zeros pass
the full problem's optimality checks, else the support grows around the failures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from pipelines.deform.bbw_settings import BBWSettings
from pipelines.deform.interior_point import (
    Progress,
    Solved,
    interior_point,
    start_point,
    started,
)
from pipelines.deform.shifted_cholesky import ShiftedCholesky


@dataclass(frozen=True)
class HandleProblem:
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
    settings : the solver's tuned knobs.
    """

    A: sp.csr_matrix
    rings: sp.csr_matrix
    coupling: np.ndarray
    start: np.ndarray
    energy: ShiftedCholesky
    system: ShiftedCholesky
    tol: float
    max_iter: int
    settings: BBWSettings


def handle_problem(A_ff: sp.csr_matrix, coupling: np.ndarray, tol: float, max_iter: int,
                   settings: BBWSettings) -> HandleProblem:
    """Factor A_FF and find the unconstrained solutions every handle's solve starts from.

    Raises ValueError when A_FF is not positive definite.
    """
    energy = ShiftedCholesky(A_ff)
    try:
        energy.factor(np.zeros(A_ff.shape[0]))
    except ArithmeticError as err:
        raise ValueError("A is not positive definite on the non-handle vertices: every "
                         "connected part of the shape needs a handle (or add eps * I to A)"
                         ) from err
    rings = sp.csr_matrix((np.ones(A_ff.nnz), A_ff.indices, A_ff.indptr), shape=A_ff.shape)
    return HandleProblem(A_ff, rings, coupling, energy.solve(-coupling), energy,
                         ShiftedCholesky(A_ff), tol, max_iter, settings)


def solve_handle(problem: HandleProblem, col: int) -> Solved:
    """One handle's solve: the weights in the box, the interior-point steps taken (on every
    phase), how much the weights changed in the last step and whether the solve converged."""
    A, f, settings = problem.A, problem.coupling[:, col], problem.settings
    first = started(start_point(A, f, problem.start[:, col], settings))
    screened = interior_point(A, f, first, problem.system, problem.tol,
                              min(problem.max_iter, settings.screen_steps), settings)
    if screened.converged or screened.steps >= problem.max_iter:
        return screened.result()
    return _solve_on_support(problem, f, screened)


def _solve_on_support(problem: HandleProblem, f: np.ndarray, screened: Progress) -> Solved:
    """Finish a handle on the vertices that may carry weight, with the rest fixed at zero.

    The support is what did not decay in the last screening step, with a margin, plus a
    margin around the suspects: the zeros that already fail the gradient test with the other
    zeros in place. A solve on it is accepted when no gradient pulls a fixed zero up
    (`wants_weight`) and no smooth lobe of weight is missing (`under_a_lobe`); else the
    support grows around the failures. Past the allowed rounds, the full iteration goes on.
    """
    A, rings, tol, max_iter = problem.A, problem.rings, problem.tol, problem.max_iter
    settings = problem.settings
    x = screened.point[0]
    decaying = (x < settings.decay * screened.previous) & (x < settings.zero_candidate)
    keep = grown(rings, ~decaying, settings.support_margin)
    gradient = cleaned_gradient(A, f, np.where(keep, x, 0.0), tol)
    suspects = ~keep & wants_weight(A, gradient, tol, settings.kkt_slack)
    keep |= grown(rings, suspects, settings.suspect_margin)
    steps = screened.steps
    for _ in range(settings.support_rounds):
        if keep.sum() > settings.max_support_fraction * len(x) or steps >= max_iter:
            break
        weights, change = np.zeros(len(x)), 0.0
        # An empty support (every weight decaying, as for a handle alone in its part) leaves
        # the all-zero candidate, checked like any other.
        if keep.any():
            support = np.flatnonzero(keep)
            A_ss = A[support][:, support].tocsr()
            run = interior_point(A_ss, f[support],
                                 started(tuple(v[support] for v in screened.point), steps),
                                 ShiftedCholesky(A_ss), tol, max_iter, settings)
            steps = run.steps
            if not run.converged:
                break
            weights[support], change = run.estimate, run.change
        gradient, zeros = cleaned_gradient(A, f, weights, tol), ~keep
        wrong = (zeros & wants_weight(A, gradient, tol, settings.kkt_slack)) | under_a_lobe(
            problem.energy, gradient, zeros, tol)
        if not wrong.any():
            return weights, steps, change, True
        keep |= grown(rings, wrong, settings.regrow)
    # The full iteration goes on from the screened point (with the budget spent, it takes no
    # step and reports that point unconverged).
    return interior_point(A, f, replace(screened, steps=steps), problem.system, tol,
                          max_iter, settings).result()


def grown(rings: sp.csr_matrix, mask: np.ndarray, count: int) -> np.ndarray:
    """The vertices within `count` rings of the masked ones in the sparsity graph."""
    for _ in range(count):
        mask = rings @ mask.astype(np.float64) > 0
    return mask


def cleaned_gradient(A: sp.csr_matrix, f: np.ndarray, weights: np.ndarray,
                     tol: float) -> np.ndarray:
    """The energy's gradient at the weights with the values below tol set to zero (the raw
    interior-point values hide real violations of optimality behind their noise)."""
    return A @ np.where(weights < tol, 0.0, weights) + f


def wants_weight(A: sp.csr_matrix, gradient: np.ndarray, tol: float,
                 kkt_slack: float) -> np.ndarray:
    """Vertices where raising the weight from zero would lower the energy: a gradient below
    -kkt_slack * tol * A_ii, beyond the solver's noise."""
    return gradient < -kkt_slack * tol * A.diagonal()


def under_a_lobe(energy: ShiftedCholesky, gradient: np.ndarray, zeros: np.ndarray,
                 tol: float) -> np.ndarray:
    """Fixed zeros that a smooth lobe of weight would cover: where A^-1, applied to the pull
    max(-gradient, 0) on the zeros, exceeds tol.

    A smooth lobe taken away leaves a gradient far below the solver's noise (the energy is
    nearly flat along smooth functions), so `wants_weight` sees at most a vertex of it; A^-1
    amplifies the pull back to the lobe's size and extent, over-estimating it since it
    ignores the bounds.
    """
    pull = np.where(zeros, np.maximum(-gradient, 0.0), 0.0)
    if not pull.any():
        return np.zeros_like(zeros)
    return zeros & (energy.solve(pull) > tol)
