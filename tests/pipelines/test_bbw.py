"""BBW with a given energy matrix against independent solvers of the same QPs on a real tet
mesh: libigl's igl.bbw (active set) and Clarabel (interior point, tight tolerances)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import igl
import numpy as np
import pytest
import scipy.sparse as sp

from pipelines.deform.bbw import (
    BBWConvergenceError,
    BBWSettings,
    bbw_weights,
    free_problem,
    solve_bbw,
)
from pipelines.deform.bbw_support import cleaned_gradient, grown, under_a_lobe, wants_weight
from pipelines.deform.bbw_workers import _preloaded
from pipelines.deform.handles import farthest_point_handles, handle_regions
from pipelines.deform.shifted_cholesky import ShiftedCholesky
from tests.benchmarks.bench_bbw import tight_reference
from tests.fixtures.tetmesh import biharmonic_energy, capsule_tets

HANDLES = 8
KKT_SLACK = BBWSettings().kkt_slack
# Largest difference from an exact solve that the default tol of 1e-5 may leave. Measured on
# ten fixture meshes (fTetWild differs from run to run) against igl.bbw and Clarabel: at most
# 1.5e-5 on the default capsule and 2.5e-5 on the long one, raw or normalized; Clarabel's own
# error is about 1e-6 (it plateaus there however tight our solve). tol 1e-4 leaves up to
# 5e-5 and 1.4e-4.
DEFAULT_TOL_ERROR = 5e-5
# At tol 1e-9 our raw weights were at most 3e-8 from igl.bbw's on the same ten meshes.
TIGHT_TOL_ERROR = 2e-7


@pytest.fixture(scope="module")
def mesh(tmp_path_factory: pytest.TempPathFactory) -> tuple[np.ndarray, np.ndarray]:
    return capsule_tets(tmp_path_factory.mktemp("tetwild"))


@pytest.fixture(scope="module")
def problem(mesh: tuple[np.ndarray, np.ndarray]) -> tuple[sp.csr_matrix, np.ndarray]:
    V, T = mesh
    return biharmonic_energy(V, T), farthest_point_handles(V, HANDLES, seed=0)


@pytest.fixture(scope="module")
def igl_weights(mesh: tuple[np.ndarray, np.ndarray], problem) -> np.ndarray:
    """igl.bbw's raw (unnormalized) weights on the same mesh and handles."""
    V, T = mesh
    _, handles = problem
    return igl.bbw(V, T, handles, np.eye(HANDLES))


@pytest.fixture(scope="module")
def clarabel_weights(problem) -> np.ndarray:
    """Raw weights of each handle's QP solved by Clarabel at a 1e-12 gap."""
    A, handles = problem
    return tight_reference(A, handles)


@pytest.fixture(scope="module")
def long_mesh(tmp_path_factory: pytest.TempPathFactory) -> tuple[np.ndarray, np.ndarray]:
    """A capsule four times as long as wide: each weight's support covers only part of it."""
    return capsule_tets(tmp_path_factory.mktemp("long"), edge_length_fac=0.05, height=4.0,
                        radius=0.3)


def normalized(weights: np.ndarray) -> np.ndarray:
    return weights / weights.sum(axis=1, keepdims=True)


def test_raw_weights_match_clarabel(problem, clarabel_weights: np.ndarray) -> None:
    A, handles = problem
    raw = solve_bbw(A, handles).weights
    assert np.abs(raw - clarabel_weights).max() <= DEFAULT_TOL_ERROR


def test_normalized_weights_match_igl_bbw_and_clarabel(problem, igl_weights: np.ndarray,
                                                       clarabel_weights: np.ndarray) -> None:
    A, handles = problem
    weights = bbw_weights(A, handles)
    assert np.abs(weights - normalized(igl_weights)).max() <= DEFAULT_TOL_ERROR
    assert np.abs(weights - normalized(clarabel_weights)).max() <= DEFAULT_TOL_ERROR


def test_a_tight_solve_agrees_with_igl_bbw(problem, igl_weights: np.ndarray) -> None:
    A, handles = problem
    raw = solve_bbw(A, handles, tol=1e-9).weights
    assert np.abs(raw - igl_weights).max() <= TIGHT_TOL_ERROR


def test_raw_solution_reports_convergence(problem) -> None:
    A, handles = problem
    solution = solve_bbw(A, handles, tol=1e-6)
    assert solution.iterations.shape == (HANDLES,) and solution.iterations.min() >= 2
    assert np.all(solution.residual <= 1e-6)
    # Raw weights are not normalized: some rows sum to more than one.
    assert solution.weights.sum(axis=1).max() > 1 + 1e-6


def test_tolerance_bounds_the_distance_to_a_tighter_solve(problem) -> None:
    A, handles = problem
    loose = solve_bbw(A, handles, tol=1e-4).weights
    tight = solve_bbw(A, handles, tol=1e-8).weights
    assert 0 < np.abs(loose - tight).max() <= 1e-3
    assert solve_bbw(A, handles, tol=1e-4).iterations.sum() < solve_bbw(
        A, handles, tol=1e-8).iterations.sum()


@pytest.mark.parametrize("workers", [1, 2])
def test_step_budget_exhaustion_is_an_error(problem, workers: int) -> None:
    A, handles = problem
    with pytest.raises(BBWConvergenceError, match="did not converge in 2"):
        solve_bbw(A, handles, max_iter=2, workers=workers)


def test_extrapolation_stops_sooner_at_the_same_accuracy(problem) -> None:
    A, handles = problem
    exact = solve_bbw(A, handles, tol=1e-9).weights
    extrapolated = solve_bbw(A, handles)
    # A rate cap of 0 turns the extrapolation off: the estimate is the iterate itself.
    plain = solve_bbw(A, handles, settings=BBWSettings(max_rate=0.0))
    assert extrapolated.iterations.sum() < plain.iterations.sum()
    assert np.abs(extrapolated.weights - exact).max() <= 3e-5
    assert np.abs(plain.weights - exact).max() <= 3e-5


def test_scaling_the_energy_does_not_change_the_weights(problem) -> None:
    A, handles = problem
    np.testing.assert_allclose(bbw_weights(1e6 * A, handles), bbw_weights(A, handles),
                               atol=1e-6)


def test_worker_processes_give_the_same_weights(problem) -> None:
    A, handles = problem
    serial = solve_bbw(A, handles, workers=1)
    parallel = solve_bbw(A, handles, workers=3)
    np.testing.assert_array_equal(parallel.weights, serial.weights)
    np.testing.assert_array_equal(parallel.iterations, serial.iterations)


def test_workers_preload_what_the_callers_main_script_imported(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # A forkserver worker runs the caller's main script again; its imports must be preloaded.
    script = types.ModuleType("__main__")
    script.json, script.Path = json, Path
    monkeypatch.setitem(sys.modules, "__main__", script)
    assert _preloaded() == ["json", "pathlib", "pipelines.deform.bbw_workers"]


def test_rejects_bad_inputs(problem) -> None:
    A, handles = problem
    with pytest.raises(ValueError, match="distinct"):
        bbw_weights(A, np.array([handles[0], handles[0]]))
    with pytest.raises(ValueError, match="square"):
        bbw_weights(A[:, :-1], handles)
    with pytest.raises(ValueError, match="lie in"):
        bbw_weights(A, np.array([A.shape[0]]))
    with pytest.raises(ValueError, match="workers"):
        bbw_weights(A, handles, workers=0)


def test_a_region_is_pinned_like_its_handle(mesh: tuple[np.ndarray, np.ndarray], problem) -> None:
    """Each handle holding its 3 nearest vertices: igl.bbw with those vertices as boundary
    conditions of the handle solves the same problems."""
    V, T = mesh
    A, handles = problem
    regions = handle_regions(V, V[handles], 3)
    pinned = np.concatenate(regions)
    owner = np.repeat(np.arange(HANDLES), [len(region) for region in regions])
    reference = igl.bbw(V, T, pinned, np.eye(HANDLES)[owner])
    ours = solve_bbw(A, handles, workers=1, regions=regions).weights
    np.testing.assert_array_equal(ours[pinned], np.eye(HANDLES)[owner])
    assert np.abs(normalized(ours) - normalized(reference)).max() < DEFAULT_TOL_ERROR
    singletons = solve_bbw(A, handles, workers=1, regions=[[h] for h in handles]).weights
    np.testing.assert_array_equal(singletons, solve_bbw(A, handles, workers=1).weights)


def test_bad_regions_are_rejected(problem) -> None:
    A, handles = problem
    others = [h for h in range(A.shape[0]) if h not in handles]
    with pytest.raises(ValueError, match="disjoint"):
        solve_bbw(A, handles[:2], regions=[[handles[0], others[0]], [handles[1], others[0]]])
    with pytest.raises(ValueError, match="its own handle"):
        solve_bbw(A, handles[:2], regions=[[others[0]], [handles[1]]])
    with pytest.raises(ValueError, match="regions for"):
        solve_bbw(A, handles[:2], regions=[[handles[0]]])


def test_a_part_without_handle_is_reported() -> None:
    path = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(4, 4)).tolil()
    path[0, 0] = path[3, 3] = 1.0
    L = sp.block_diag([path, path]).tocsr()
    with pytest.raises(ValueError, match="contain no handle"):
        bbw_weights((L @ L).tocsr(), np.array([0, 1]))


def test_an_energy_singular_on_the_free_vertices_is_reported() -> None:
    # Connected, positive semi-definite, but of rank one: no unique minimizer.
    with pytest.raises(ValueError, match="not positive definite"):
        bbw_weights(sp.csr_matrix(np.ones((4, 4))), np.array([0]))


@pytest.mark.parametrize("screen_steps", [3, 5])
def test_a_handle_alone_in_its_part_gets_zero_weight_elsewhere(problem, screen_steps: int) -> None:
    # A handle on an isolated vertex pulls on no free vertex, so its weight decays everywhere
    # and the support reduction is left with no vertex to solve on. Seen at the default
    # settings on a ball-pivoting mesh of an anny test shape; fewer screening steps bring it
    # about on the capsule.
    A, handles = problem
    n = A.shape[0]
    lone = sp.block_diag([A, sp.eye(1) * A.diagonal().mean()]).tocsr()
    solution = solve_bbw(lone, np.append(handles, n), workers=1,
                         settings=BBWSettings(screen_steps=screen_steps))
    assert (solution.weights[:n, -1] == 0).all() and solution.weights[n, -1] == 1
    reference = solve_bbw(A, handles, workers=1)
    assert np.abs(solution.weights[:n, :-1] - reference.weights).max() <= DEFAULT_TOL_ERROR


@pytest.mark.parametrize("margin", [3, 0])
def test_support_reduction_matches_igl_bbw(long_mesh, margin: int) -> None:
    # margin 0 (around the decaying weights and the suspects) keeps too few vertices free, so
    # the optimality check must grow the support.
    V, T = long_mesh
    A, handles = biharmonic_energy(V, T), farthest_point_handles(V, HANDLES, seed=0)
    solution = solve_bbw(A, handles, settings=BBWSettings(support_margin=margin,
                                                          suspect_margin=margin))
    # Only zeros fixed by the support reduction are exact (interior points stay inside).
    assert (solution.weights == 0).any()
    reference = igl.bbw(V, T, handles, np.eye(HANDLES))
    assert np.abs(normalized(solution.weights) - normalized(reference)).max() <= DEFAULT_TOL_ERROR


@pytest.fixture(scope="module")
def sparse_handle(long_mesh) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """(A_FF, f, free weights) of the long capsule's handle with the most zeros fixed by the
    support reduction, solved to 1e-8."""
    V, T = long_mesh
    A, handles = biharmonic_energy(V, T), farthest_point_handles(V, HANDLES, seed=0)
    free = np.setdiff1d(np.arange(len(V)), handles)
    A_ff, coupling = free_problem(A, handles, free)
    all_weights = solve_bbw(A, handles, tol=1e-8).weights[free]
    col = int(np.argmax((all_weights == 0).sum(axis=0)))
    return A_ff, coupling[:, col], all_weights[:, col]


def test_optimality_check_flags_a_weight_taken_away(sparse_handle) -> None:
    A_ff, f, weights = sparse_handle
    weights = weights.copy()
    zeros = weights == 0
    assert zeros.any()
    gradient = cleaned_gradient(A_ff, f, weights, 1e-5)
    assert not (wants_weight(A_ff, gradient, 1e-5, KKT_SLACK) & zeros).any()
    taken = np.flatnonzero((weights > 0.2) & (weights < 0.8))[0]
    weights[taken] = 0.0
    gradient = cleaned_gradient(A_ff, f, weights, 1e-5)
    assert wants_weight(A_ff, gradient, 1e-5, KKT_SLACK)[taken]


def test_lobe_check_sees_the_thin_edge_of_a_support_taken_away(sparse_handle) -> None:
    A_ff, f, weights = sparse_handle
    energy = ShiftedCholesky(A_ff)
    energy.factor(np.zeros(A_ff.shape[0]))
    zeros = weights == 0
    gradient = cleaned_gradient(A_ff, f, weights, 1e-5)
    assert not under_a_lobe(energy, gradient, zeros, 1e-5).any()
    edge = (weights > 1e-4) & (weights < 1e-2)
    assert edge.sum() > 10
    taken = np.where(edge, 0.0, weights)
    gradient = cleaned_gradient(A_ff, f, taken, 1e-5)
    flagged = under_a_lobe(energy, gradient, zeros | edge, 1e-5)
    assert flagged[edge].mean() > 0.5 and not flagged[~(zeros | edge)].any()


def test_rings_grow_along_the_sparsity_graph() -> None:
    path = sp.diags([1.0, 2.0, 1.0], [-1, 0, 1], shape=(7, 7), format="csr")
    seed = np.zeros(7, dtype=bool)
    seed[3] = True
    np.testing.assert_array_equal(grown(path, seed, 2),
                                  [False, True, True, True, True, True, False])


@pytest.mark.parametrize("knob", [{"max_rate": 1.0}, {"step_to_boundary": 1.0},
                                  {"start_margin": 0.5}])
def test_settings_that_break_the_iteration_are_rejected(knob: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(knob))):
        BBWSettings(**knob)


def test_an_unguarded_calling_script_gets_an_error_that_says_so(tmp_path: Path) -> None:
    # Workers run the caller's main script again; without a __main__ guard they die at start.
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import numpy as np\nimport scipy.sparse as sp\n"
        "from pipelines.deform.bbw import solve_bbw\n"
        "n = 50\n"
        "L = sp.diags([np.ones(n - 1), -2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1]).tocsr()\n"
        "A = (L.T @ L + 1e-6 * sp.eye(n)).tocsr()\n"
        "solve_bbw(A, np.array([0, 25, 49]), workers=2)\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, env=env)
    assert run.returncode != 0
    assert "if __name__ == " in run.stderr and "--bbw-workers 1" in run.stderr
