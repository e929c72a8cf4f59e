"""Each baseline gives sane weights: the point-cloud Laplacians on 1000 points sampled from a
capsule surface, the reconstruction baselines on a capsule's tet-mesh vertices (a volumetric
cloud, as the evaluator gives) with a sample of its surface to reconstruct from."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipelines.deform.handles import farthest_point_handles
from pipelines.evaluation.baselines.reconstruction import (
    RECONSTRUCTIONS,
    BaselineFailure,
    handle_vertices,
    knn_graph_laplacian,
    laplacian_weights,
    nmlap,
    pcd_laplace,
    reconstruct_tets,
    tet_interpolation,
)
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


def assert_sane(weights: np.ndarray, handles: np.ndarray, own: float) -> None:
    """Bounded, partition of unity, and at least `own` at each handle's own point."""
    assert weights.shape[1] == HANDLES
    assert weights.min() >= 0 and weights.max() <= 1
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-9)
    assert weights[handles, np.arange(HANDLES)].min() >= own


@pytest.mark.parametrize("name", sorted(LAPLACIANS))
def test_point_cloud_laplacians_follow_igl_convention(name: str, points: np.ndarray) -> None:
    L, mass = LAPLACIANS[name](points)
    assert L.shape == (len(points), len(points)) and mass.shape == (len(points),)
    assert abs(L - L.T).max() < 1e-9 * abs(L).max()
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-9 * abs(L).max())
    assert np.all(L.diagonal() < 0) and np.all(mass > 0)


@pytest.mark.parametrize("name", sorted(LAPLACIANS))
def test_point_cloud_laplacian_weights(name: str, points: np.ndarray,
                                       handles: np.ndarray) -> None:
    L, mass = LAPLACIANS[name](points)
    assert_sane(laplacian_weights(name, L, mass, handles), handles, own=1.0 - 1e-9)


@pytest.mark.parametrize("method", RECONSTRUCTIONS)
def test_reconstruction_weights_on_a_volumetric_cloud(method: str, volume_points: np.ndarray,
                                                      points: np.ndarray) -> None:
    handles = farthest_point_handles(volume_points, HANDLES, seed=0)
    tets = reconstruct_tets(volume_points, points, method)
    weights = tets.weights(handles, tol=1e-6)
    assert weights.shape == (len(volume_points), HANDLES)
    assert weights.min() >= 0 and weights.max() <= 1
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-9)
    assert weights[handles, np.arange(HANDLES)].min() >= 0.5


def test_reconstruction_drops_components_without_handles(volume_points: np.ndarray,
                                                         points: np.ndarray) -> None:
    # Debris beside the shape: a small second capsule whose tets hold no handle. The last query
    # point lies inside it, so it must be carried to the nearest tet of the kept component.
    offset = np.array([1.5, 0.0, 0.0])
    debris = np.vstack([points, points[::4] * 0.4 + offset])
    query = np.vstack([volume_points, offset])
    tets = reconstruct_tets(query, debris, "marching_cubes")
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


def test_disconnected_operator_is_a_baseline_failure(points: np.ndarray,
                                                     handles: np.ndarray) -> None:
    far = np.vstack([points, points[:50] + 100.0])
    L, mass = knn_graph_laplacian(far, k=5)
    with pytest.raises(BaselineFailure, match="knn_graph"):
        laplacian_weights("knn_graph", L, mass, handles)


def test_tet_interpolation_reproduces_linear_functions() -> None:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    T = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    query = np.array([[0.1, 0.2, 0.3], [0.6, 0.6, 0.6], [0.2, 0.2, 0.2]])
    tets, bary = tet_interpolation(query, V, T)
    np.testing.assert_array_equal(tets, [0, 1, 0])
    np.testing.assert_allclose(np.einsum("nc,ncd->nd", bary, V[T[tets]]), query, atol=1e-12)
    outside = tet_interpolation(np.array([[-1.0, -1.0, -1.0]]), V, T)[1]
    assert outside.min() >= 0 and outside.sum() == pytest.approx(1.0)
