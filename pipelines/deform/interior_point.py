"""A primal-dual interior-point solver for min 1/2 x^T A x + f^T x s.t. 0 <= x <= 1.

Mehrotra's predictor-corrector method with Gondzio's centrality correctors, which reuse a
step's factorization to lengthen it. Late in the iteration the iterates converge linearly at a
steady rate, so an extrapolation of the last two iterates, not the iterate itself, is the
answer and what the stopping test watches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from pipelines.deform.bbw_settings import BBWSettings
from pipelines.deform.shifted_cholesky import ShiftedCholesky

# (x, t, z, s): weights, their upper slack t = 1 - x, and the multipliers of x >= 0 and t >= 0.
Point = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
# (dx, dz, ds): a step of a Point; t moves by -dx.
Direction = tuple[np.ndarray, np.ndarray, np.ndarray]
# A finished solve: the weights in the box, steps taken, their last change, convergence.
Solved = tuple[np.ndarray, int, float, bool]


@dataclass(frozen=True)
class Progress:
    """Where an interior-point run stands: point = (x, t, z, s), x before the last step, the
    extrapolated weights (in the box), the last step's size, how much the extrapolated
    weights changed in it, and the steps taken so far."""

    point: Point
    previous: np.ndarray
    estimate: np.ndarray
    moved: float
    change: float
    steps: int
    converged: bool

    def result(self) -> Solved:
        """Extrapolated weights, steps, their last change, convergence."""
        return self.estimate, self.steps, self.change, self.converged


def started(point: Point, steps: int = 0) -> Progress:
    """A run about to start from point, after `steps` steps spent elsewhere."""
    return Progress(point, point[0], np.clip(point[0], 0.0, 1.0), np.inf, np.inf, steps, False)


def start_point(A: sp.csr_matrix, f: np.ndarray, start: np.ndarray,
                settings: BBWSettings) -> Point:
    """(x, t, z, s) inside the box and the dual cone, near the unconstrained solution."""
    x = np.clip(start, settings.start_margin, 1.0 - settings.start_margin)
    gradient = A @ x + f
    return (x, 1.0 - x, np.maximum(gradient, 0.0) + settings.start_dual,
            np.maximum(-gradient, 0.0) + settings.start_dual)


def interior_point(A: sp.csr_matrix, f: np.ndarray, progress: Progress,
                   system: ShiftedCholesky, tol: float, max_steps: int,
                   settings: BBWSettings) -> Progress:
    """Run the iteration on from progress (`started` for a new run) until it has converged or
    taken max_steps in all.

    The primal slack t = 1 - x is its own variable so that weights near 1 keep their precision.
    `system` must factor A + diag(d). Near the solution the iterates converge linearly at a
    rate r, so each step extrapolates x + (x - x_previous) r / (1 - r), with r the ratio of
    the last two step sizes (capped at `settings.max_rate`), and the run stops when that
    estimate, not x, stops moving.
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
        target = min((mu_affine / mu) ** 3, settings.max_centering) * mu
        dx, dz, ds = affine
        direction = _newton_direction(system, dual, point, x * z + dx * dz - target,
                                      t * s - dx * ds - target)
        direction, alpha = _centrality_correctors(system, point, direction, target, settings)
        alpha = min(1.0, settings.step_to_boundary * alpha)
        previous = x
        x, t, z, s = _stepped(point, direction, alpha)
        last, moved = moved, alpha * np.abs(direction[0]).max()
        rate = min(moved / last, settings.max_rate) if last > 0 else 0.0
        extrapolated = np.clip(x + (x - previous) * (rate / (1.0 - rate)), 0.0, 1.0)
        change = np.abs(extrapolated - estimate).max()
        estimate = extrapolated
        mu = _mean_complementarity((x, t, z, s))
    return Progress((x, t, z, s), previous, estimate, moved, change, steps,
                    _converged(change, mu, tol))


def _centrality_correctors(system: ShiftedCholesky, point: Point, direction: Direction,
                           target: float, settings: BBWSettings) -> tuple[Direction, float]:
    """Gondzio's multiple centrality correctors: pull the complementarity products of a
    longer trial step into a box around the centering target, and keep each correction that
    lengthens the step. Costs one solve per corrector, not a factorization.

    Returns the direction and its largest step to the boundary.
    """
    alpha = _step_length(point, direction)
    low, high = (bound * target for bound in settings.centrality_box)
    grow, reach = settings.trial_step
    for _ in range(settings.correctors):
        if alpha >= 1.0:
            break
        trial = min(1.0, grow * alpha + reach)
        x, t, z, s = _stepped(point, direction, trial)
        gz, gs = (np.maximum(np.clip(v, low, high) - v, -high) for v in (x * z, t * s))
        correction = _newton_direction(system, np.zeros_like(x), point, -gz, -gs)
        candidate = tuple(d + c for d, c in zip(direction, correction, strict=True))
        longer = _step_length(point, candidate)
        if longer < alpha + settings.min_step_gain * (1.0 - alpha):
            break
        direction, alpha = candidate, longer
    return direction, alpha


def _stepped(point: Point, direction: Direction, alpha: float) -> Point:
    """(x, t, z, s) after a step alpha along (dx, dz, ds); the slack t moves by -dx."""
    x, t, z, s = point
    dx, dz, ds = direction
    return x + alpha * dx, t - alpha * dx, z + alpha * dz, s + alpha * ds


def _mean_complementarity(point: Point) -> float:
    """mu = (x^T z + t^T s) / 2n."""
    x, t, z, s = point
    return float(x @ z + t @ s) / (2 * len(x))


def _step_length(point: Point, direction: Direction) -> float:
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


def _newton_direction(system: ShiftedCholesky, dual: np.ndarray, point: Point,
                      rz: np.ndarray, rs: np.ndarray) -> Direction:
    """Step (dx, dz, ds) of the KKT system linearized at point = (x, t, z, s), with the
    complementarity residuals rz (of x z) and rs (of t s) to remove; the primal slack moves by
    -dx. The factorization of A + diag(z / x + s / t) must be current."""
    x, t, z, s = point
    dx = system.solve(-dual - rz / x + rs / t)
    return dx, -(rz + z * dx) / x, -(rs - s * dx) / t
