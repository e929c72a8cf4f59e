"""Farthest point handles and surface correspondence transfer."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipelines.deform.handles import closest_surface_points, farthest_point_handles, transfer_points


def test_farthest_point_handles_follow_the_greedy_rule() -> None:
    points = np.random.default_rng(0).uniform(size=(300, 3))
    chosen = farthest_point_handles(points, 12, seed=3)
    assert chosen.dtype == np.int64 and np.unique(chosen).size == 12
    np.testing.assert_array_equal(chosen, farthest_point_handles(points, 12, seed=3))
    for step in range(1, 12):
        gap = np.linalg.norm(points[:, None] - points[chosen[:step]][None], axis=-1).min(axis=1)
        assert gap[chosen[step]] == pytest.approx(gap.max())
    with pytest.raises(ValueError, match="count"):
        farthest_point_handles(points, 301, seed=0)


def test_closest_points_and_transfer_to_a_moved_copy() -> None:
    box = trimesh.creation.box([1.0, 2.0, 3.0])
    query = np.array([[0.0, 0.0, 2.0], [0.9, 0.1, 0.2], [0.1, -0.2, 0.3]])
    faces, bary = closest_surface_points(box.vertices, box.faces, query)
    np.testing.assert_allclose(bary.sum(axis=1), 1.0)
    on_surface = transfer_points(faces, bary, box.vertices, box.faces)
    np.testing.assert_allclose(on_surface[0], [0, 0, 1.5], atol=1e-12)
    np.testing.assert_allclose(on_surface[1], [0.5, 0.1, 0.2], atol=1e-12)
    affine = np.array([[2.0, 0.1, 0], [0, 1, 0.3], [0, 0, 1.5]])
    moved = transfer_points(faces, bary, box.vertices @ affine.T + [1, 2, 3], box.faces)
    np.testing.assert_allclose(moved, on_surface @ affine.T + [1, 2, 3], atol=1e-12)
