"""Each baseline gives sane weights: the point-cloud Laplacians on 1000 points sampled from a
capsule surface, the reconstruction baselines on a capsule's tet-mesh vertices (a volumetric
cloud, as the evaluator gives) with a sample of its surface to reconstruct from."""

from __future__ import annotations

import dataclasses

import igl
import numpy as np
import pytest
import trimesh

from pipelines.deform.bbw import BBWConvergenceError, bbw_weights
from pipelines.deform.handles import farthest_point_handles, handle_regions, handle_vertices
from pipelines.evaluation.baselines.delaunay import (
    delaunay_tets,
    enclosed_delaunay_tets,
    surface_delaunay_laplacian,
    tet_laplacian,
)
from pipelines.evaluation.baselines.pointcloud import knn_graph_laplacian, nmlap, pcd_laplace
from pipelines.evaluation.baselines.reconstruction import reconstruct_tets, tet_interpolation
from pipelines.evaluation.baselines.surfaces import RECONSTRUCTIONS
from pipelines.evaluation.methods import BASELINES, SolverSettings
from pipelines.evaluation.shapes import EvalShape
from pipelines.inference.assemble import energy_matrix
from tests.fixtures.tetmesh import capsule_tets

HANDLES = 6
LAPLACIANS = {"nmlap": nmlap, "pcd_laplace": pcd_laplace, "knn_graph": knn_graph_laplacian}


@pytest.fixture(scope="module")
def capsule() -> trimesh.Trimesh:
    return trimesh.creation.capsule(height=1.0, radius=0.4, count=[24, 24])


@pytest.fixture(scope="module")
def points(capsule: trimesh.Trimesh) -> np.ndarray:
    return trimesh.sample.sample_surface(capsule, 1000, seed=0)[0]


@pytest.fixture(scope="module")
def volume_points(tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    return capsule_tets(tmp_path_factory.mktemp("capsule"))[0]


@pytest.fixture(scope="module")
def handles(points: np.ndarray) -> np.ndarray:
    return farthest_point_handles(points, HANDLES, seed=0)


@pytest.mark.parametrize("name", sorted(LAPLACIANS))
def test_point_cloud_laplacians_follow_igl_convention(name: str, points: np.ndarray) -> None:
    L, mass = LAPLACIANS[name](points)
    assert L.shape == (len(points), len(points)) and mass.shape == (len(points),)
    assert abs(L - L.T).max() < 1e-9 * abs(L).max()
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-9 * abs(L).max())
    assert np.all(L.diagonal() < 0) and np.all(mass > 0)


def points_only(points: np.ndarray) -> EvalShape:
    """A shape that holds nothing but its points: a method that reads more fails on it."""
    return EvalShape(ref=None, points=points, L=None, mass=None, surface=None)


def assert_falls_along_height(points: np.ndarray, weights: np.ndarray) -> None:
    """The first column (a handle at the bottom pole) falls from the bottom to the top."""
    bottom = weights[np.argsort(points[:, 2]), 0]
    rank_correlation = np.corrcoef(np.argsort(np.argsort(bottom)), np.arange(len(bottom)))[0, 1]
    assert rank_correlation < -0.95
    assert bottom[:20].mean() > 0.9 and bottom[-20:].mean() < 0.1


def poles(points: np.ndarray) -> np.ndarray:
    return np.array([points[:, 2].argmin(), points[:, 2].argmax()])


@pytest.mark.parametrize("method", RECONSTRUCTIONS)
def test_reconstruction_weights_on_a_volumetric_cloud(method: str, volume_points: np.ndarray,
                                                      points: np.ndarray) -> None:
    tets = reconstruct_tets(volume_points, points, method, fills_volume=False)
    assert_falls_along_height(volume_points, tets.weights(poles(volume_points), tol=1e-6))


def test_pinned_tet_vertices_hold_their_handles_weight(volume_points: np.ndarray,
                                                      points: np.ndarray) -> None:
    """With pin=6 each handle holds its 6 nearest tet vertices at 1: query points placed on
    those vertices read exactly 1, and the weights still fall along the capsule."""
    tets = reconstruct_tets(volume_points, points, "marching_cubes", fills_volume=False)
    query = np.vstack([volume_points, tets.vertices])
    found, bary = tet_interpolation(query, tets.vertices, tets.tets)
    tets = dataclasses.replace(tets, points=query, point_tets=found, point_bary=bary)
    handles = poles(volume_points)
    weights = tets.weights(handles, tol=1e-6, pin=6)
    assert_falls_along_height(volume_points, weights[:len(volume_points)])
    for k, region in enumerate(handle_regions(tets.vertices, query[handles], 6)):
        assert len(region) == 6
        np.testing.assert_allclose(weights[len(volume_points) + region, k], 1.0, atol=1e-9)


@pytest.mark.parametrize("name", sorted(LAPLACIANS))
def test_point_cloud_baselines_give_weights_that_fall_along_the_capsule(
        name: str, points: np.ndarray) -> None:
    # Two handles at the capsule's poles. A broken operator (wrong neighbours or masses) gives
    # weights unrelated to height; the row sums and bounds alone hold by construction.
    weights = BASELINES[name](SolverSettings()).prepare(points_only(points))(poles(points))
    assert_falls_along_height(points, weights)


def test_reconstruction_drops_components_without_handles(volume_points: np.ndarray,
                                                         points: np.ndarray) -> None:
    # Debris beside the shape: a small second capsule whose tets hold no handle. The last query
    # point lies inside it, so it must be carried to the nearest tet of the kept component.
    offset = np.array([1.5, 0.0, 0.0])
    debris = np.vstack([points, points[::4] * 0.4 + offset])
    query = np.vstack([volume_points, offset])
    tets = reconstruct_tets(query, debris, "marching_cubes", fills_volume=False)
    assert len(np.unique(tets.component)) >= 2
    handles = farthest_point_handles(volume_points, HANDLES, seed=0)
    weights = tets.weights(handles, tol=1e-6)
    assert weights.min() >= 0 and weights.max() <= 1
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-9)
    # fTetWild's tets differ run to run, so compare with the range over the points nearest the
    # debris rather than with the single nearest one.
    nearest = np.argsort(np.linalg.norm(volume_points - offset, axis=1))[:8]
    assert np.all(weights[-1] >= weights[nearest].min(axis=0) - 0.1)
    assert np.all(weights[-1] <= weights[nearest].max(axis=0) + 0.1)


def test_colliding_handles_get_distinct_vertices() -> None:
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [10, 0, 0]])
    chosen = handle_vertices(vertices, np.array([[0.1, 0, 0], [0.0, 0, 0], [2.9, 0, 0]]))
    np.testing.assert_array_equal(chosen, [0, 1, 2])


def test_disconnected_operator_fails_the_method(points: np.ndarray, handles: np.ndarray) -> None:
    # A second cluster far away holds no handle: BBW has no solution there, and the evaluator's
    # method must raise (the evaluator counts the failure) rather than return weights.
    far = np.vstack([points, points[:50] + 100.0])
    solve = BASELINES["knn_graph"](SolverSettings()).prepare(points_only(far))
    with pytest.raises((ValueError, BBWConvergenceError)):
        solve(handles)


def test_tet_interpolation_reproduces_linear_functions() -> None:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    T = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    query = np.array([[0.1, 0.2, 0.3], [0.6, 0.6, 0.6], [0.2, 0.2, 0.2]])
    tets, bary = tet_interpolation(query, V, T)
    np.testing.assert_array_equal(tets, [0, 1, 0])
    np.testing.assert_allclose(np.einsum("nc,ncd->nd", bary, V[T[tets]]), query, atol=1e-12)
    outside = tet_interpolation(np.array([[-1.0, -1.0, -1.0]]), V, T)[1]
    assert outside.min() >= 0 and outside.sum() == pytest.approx(1.0)


def test_enclosed_delaunay_tets_drop_the_tets_between_two_parts() -> None:
    # Two capsules side by side with a gap: the Delaunay tets of their surface points fill the
    # gap too, and the inside test must keep none that joins the two.
    left = trimesh.creation.capsule(height=1.0, radius=0.3, count=[12, 12])
    right = left.copy()
    right.apply_translation([0.8, 0.0, 0.0])
    both = trimesh.util.concatenate([left, right])
    points = np.asarray(both.vertices)
    tets = enclosed_delaunay_tets(points, both.vertices, both.faces)
    side = points[:, 0] > 0.4
    assert len(tets) > 0
    assert not np.any(side[tets].any(axis=1) & ~side[tets].all(axis=1))
    enclosed = abs(igl.volume(points, tets)).sum()
    assert enclosed == pytest.approx(left.volume + right.volume, rel=0.1)


def test_delaunay_baseline_follows_igl_convention_on_a_volumetric_cloud(
        volume_points: np.ndarray) -> None:
    L, mass = surface_delaunay_laplacian(volume_points)
    assert L.shape == (len(volume_points),) * 2 and mass.shape == (len(volume_points),)
    assert abs(L - L.T).max() < 1e-9 * abs(L).max()
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-9 * abs(L).max())
    assert np.all(L.diagonal() < 0) and np.all(mass > 0)
    weights = BASELINES["ball_pivoting_delaunay"](SolverSettings()).prepare(
        points_only(volume_points))(poles(volume_points))
    assert_falls_along_height(volume_points, weights)


def test_points_in_no_kept_tet_are_joined_at_the_scale_of_the_tets() -> None:
    # Keep only the Delaunay tets of a bar's left half: the right half's points are in no tet,
    # and BBW must still converge with handles among them, each holding its neighbours.
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (1500, 3)) * [1.0, 0.3, 0.3]
    tets = delaunay_tets(points).tets
    tets = tets[points[tets].mean(axis=1)[:, 0] < 0.0]
    in_tets = np.bincount(tets.ravel(), minlength=len(points)) > 0
    L, mass = tet_laplacian(points, tets)
    A = energy_matrix(L, 1.0 / mass, 1e-8)
    diagonal = A.diagonal()
    assert np.median(diagonal[~in_tets]) > 1e-2 * np.median(diagonal[in_tets])
    handles = np.asarray(farthest_point_handles(points, 6, seed=0))
    assert not in_tets[handles].all()
    weights = bbw_weights(A, handles, workers=1)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    for column in np.flatnonzero(~in_tets[handles]):
        distance = np.linalg.norm(points - points[handles[column]], axis=1)
        assert weights[np.argsort(distance)[1:9], column].min() > 0.5
