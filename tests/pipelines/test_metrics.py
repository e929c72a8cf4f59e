"""Metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.evaluation.metrics import chamfer_distance, hausdorff_distance, weight_l1


def test_weight_l1_is_a_mean_over_points_and_handles_times_100() -> None:
    gt = np.array([[1.0, 0.0], [0.5, 0.5]])
    pred = np.array([[0.8, 0.2], [0.5, 0.5]])
    assert weight_l1(gt, pred) == pytest.approx(100 * (0.2 + 0.2) / 4)
    assert weight_l1(gt, gt) == 0
    with pytest.raises(ValueError, match="same shape"):
        weight_l1(gt, pred[:1])


def test_chamfer_and_hausdorff_on_three_points() -> None:
    a = np.array([[0.0, 0, 0], [1, 0, 0]])
    b = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0]])
    # a -> b: 0, 0; b -> a: 0, 0, 2.
    assert chamfer_distance(a, b) == pytest.approx((0 + 2 / 3) / 2)
    assert hausdorff_distance(a, b) == pytest.approx(2.0)
    assert chamfer_distance(b, a) == pytest.approx(chamfer_distance(a, b))


def test_distances_are_euclidean_not_squared() -> None:
    a = np.zeros((1, 3))
    b = np.array([[3.0, 4.0, 0.0]])
    assert chamfer_distance(a, b) == pytest.approx(5.0)
    assert hausdorff_distance(a, b) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="non-empty"):
        chamfer_distance(a, np.zeros((0, 3)))
