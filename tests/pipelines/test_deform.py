"""Linear blend deformation and random smooth handle displacements."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.deform.blend import deform_affine, deform_points, random_smooth_displacements


def _weights(rng: np.random.Generator, n: int, h: int) -> np.ndarray:
    raw = rng.uniform(size=(n, h))
    return raw / raw.sum(axis=1, keepdims=True)


def test_moving_all_handles_by_one_vector_translates_the_shape() -> None:
    rng = np.random.default_rng(0)
    points, handles = rng.normal(size=(50, 3)), rng.normal(size=(4, 3))
    shift = np.array([0.3, -1.0, 2.0])
    moved = deform_points(points, _weights(rng, 50, 4), handles, handles + shift)
    np.testing.assert_allclose(moved, points + shift)


def test_each_handle_moves_the_points_by_its_weight() -> None:
    points = np.zeros((2, 3))
    weights = np.array([[1.0, 0.0], [0.25, 0.75]])
    handles = np.zeros((2, 3))
    targets = np.array([[1.0, 0, 0], [0, 2.0, 0]])
    np.testing.assert_allclose(deform_points(points, weights, handles, targets),
                               [[1, 0, 0], [0.25, 1.5, 0]])


def test_affine_blend_of_one_rigid_motion_is_that_motion() -> None:
    rng = np.random.default_rng(1)
    points = rng.normal(size=(30, 3))
    angle = 0.7
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                         [0, 0, 1]])
    transform = np.hstack([rotation, [[1.0], [2.0], [3.0]]])
    moved = deform_affine(points, _weights(rng, 30, 3), np.repeat(transform[None], 3, axis=0))
    np.testing.assert_allclose(moved, points @ rotation.T + [1, 2, 3])
    identity = np.repeat(np.eye(3, 4)[None], 3, axis=0)
    np.testing.assert_allclose(deform_affine(points, _weights(rng, 30, 3), identity), points)


def test_random_displacements_are_seeded_scaled_and_smooth() -> None:
    rng = np.random.default_rng(2)
    handles = rng.uniform(size=(40, 3))
    first = random_smooth_displacements(handles, seed=5, magnitude=0.1)
    np.testing.assert_array_equal(first, random_smooth_displacements(handles, 5, 0.1))
    assert not np.allclose(first, random_smooth_displacements(handles, 6, 0.1))
    diagonal = np.linalg.norm(np.ptp(handles, axis=0))
    assert np.linalg.norm(first, axis=1).max() == pytest.approx(0.1 * diagonal)
    # Smooth: the two closest handles move much more alike than two random ones do on average.
    gaps = np.linalg.norm(handles[:, None] - handles[None], axis=-1) + np.eye(40) * 9
    i, j = np.unravel_index(gaps.argmin(), gaps.shape)
    spread = np.linalg.norm(first[:, None] - first[None], axis=-1).mean()
    assert np.linalg.norm(first[i] - first[j]) < 0.5 * spread


def test_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="one row per point"):
        deform_points(np.zeros((3, 3)), np.zeros((2, 1)), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="transforms"):
        deform_affine(np.zeros((3, 3)), np.ones((3, 2)) / 2, np.zeros((3, 3, 4)))
