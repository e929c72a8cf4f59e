"""The tuned knobs of the BBW solver, in one frozen settings object."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BBWSettings:
    """How `solve_bbw` runs its interior-point iteration and its support reduction.

    The defaults are the tuned values (tests/benchmarks/BBW.md has the measurements behind
    them); the weights agree with an exact solve to about tol for any sensible values, only the
    step counts change. Tests use other values to switch parts of the method off.
    """

    # Fraction of the way to the boundary of the box (or of the dual cone) a step may go.
    step_to_boundary: float = 0.99
    # The start keeps weights this far inside the box.
    start_margin: float = 0.05
    # Duals start at the positive part of the gradient plus this.
    start_dual: float = 1e-2
    # Mehrotra's centering target, (mu_affine / mu)^3 mu, is capped at this fraction of mu.
    max_centering: float = 0.1
    # Gondzio centrality correctors per step.
    correctors: int = 2
    # The box correctors pull complementarity products into, as multiples of the target.
    centrality_box: tuple[float, float] = (0.1, 10.0)
    # The least step gain, as a fraction of 1 - alpha, for which a corrector is kept.
    min_step_gain: float = 0.01
    # A corrector aims at the trial step min(1, a * alpha + b) for (a, b).
    trial_step: tuple[float, float] = (1.5, 0.1)
    # Cap of the convergence rate the extrapolation assumes (0 turns extrapolation off).
    max_rate: float = 0.8
    # Fewest free vertices for which `workers=None` starts worker processes.
    parallel_min_free: int = 500
    # Steps on every free vertex before the support reduction looks for zeros.
    screen_steps: int = 8
    # A weight that shrank below this times its previous value in the last step...
    decay: float = 0.75
    # ...and is below this is taken for zero.
    zero_candidate: float = 0.05
    # Rings of A's sparsity graph around the weights taken for nonzero that stay free.
    support_margin: int = 3
    # Rings the support grows by around fixed zeros that fail the optimality checks.
    regrow: int = 2
    # Most solves on a support before the full iteration simply goes on.
    support_rounds: int = 3
    # A support holding more than this fraction of the free vertices is not worth solving.
    max_support_fraction: float = 0.9
    # A zero weight is optimal when its gradient is above -kkt_slack * tol * A_ii.
    kkt_slack: float = 0.1
    # Rings around the screened zeros that already fail that test (suspects) that stay free.
    suspect_margin: int = 3

    def __post_init__(self) -> None:
        if not 0 < self.step_to_boundary < 1:
            raise ValueError("step_to_boundary must lie in (0, 1)")
        if not 0 <= self.max_rate < 1:
            raise ValueError("max_rate must lie in [0, 1)")
        if not 0 < self.start_margin < 0.5:
            raise ValueError("start_margin must lie in (0, 0.5)")


# The tuned values, the default of every function that takes settings.
DEFAULT_SETTINGS = BBWSettings()
