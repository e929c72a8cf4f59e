"""fibonacci_sphere: unit directions that cover the sphere evenly."""

from __future__ import annotations

import numpy as np

from datagen.geometry import fibonacci_sphere


def test_directions_are_unit_and_spread_evenly() -> None:
    directions = fibonacci_sphere(500)
    assert directions.shape == (500, 3)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    # evenly spread: the mean is near the centre and each octant holds about an eighth
    assert np.linalg.norm(directions.mean(axis=0)) < 0.01
    octants = np.unique((directions > 0) @ np.array([1, 2, 4]), return_counts=True)[1]
    assert len(octants) == 8 and octants.min() > 0.11 * 500 and octants.max() < 0.14 * 500
