"""Farthest point handles and surface correspondence transfer."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipelines.deform.handles import (
    closest_surface_points,
    farthest_point_handles,
    handle_regions,
    handle_vertices,
    transfer_points,
)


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


def test_handle_regions_are_disjoint_and_nearest_first() -> None:
    points = np.random.default_rng(1).uniform(size=(200, 3))
    at = np.array([[0.5, 0.5, 0.5], [0.52, 0.5, 0.5], [0.0, 0.0, 0.0]])
    regions = handle_regions(points, at, 5)
    assert [len(region) for region in regions] == [5, 5, 5]
    np.testing.assert_array_equal([region[0] for region in regions], handle_vertices(points, at))
    everything = np.concatenate(regions)
    assert np.unique(everything).size == everything.size
    # The first handle takes the 5 free vertices nearest its point (none is another's own).
    order = np.argsort(np.linalg.norm(points - at[0], axis=1))
    own = set(handle_vertices(points, at)[1:].tolist())
    expected = [regions[0][0]] + [v for v in order if v != regions[0][0] and v not in own][:4]
    np.testing.assert_array_equal(regions[0], expected)
    assert [len(region) for region in handle_regions(points, at, 1)] == [1, 1, 1]
    assert sum(map(len, handle_regions(points[:7], at, 5))) == 7
    with pytest.raises(ValueError, match="at least one"):
        handle_regions(points, at, 0)
