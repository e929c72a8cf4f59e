"""Baselines of the paper's evaluation: point-cloud Laplacians and surface reconstruction +
fTetWild + libigl, each computed from the evaluated points alone."""

from __future__ import annotations

import numpy as np


class BaselineFailure(RuntimeError):  # noqa: N818 (name fixed by the evaluator)
    """A baseline could not produce weights; `method` and `reason` say which and why."""

    def __init__(self, method: str, reason: str) -> None:
        super().__init__(f"{method}: {reason}")
        self.method = method
        self.reason = reason


def as_points(points: np.ndarray) -> np.ndarray:
    """Points as a float64 [n, 3] array with n >= 4."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise ValueError(f"points must be an [n, 3] array with n >= 4, got {points.shape}")
    return points
