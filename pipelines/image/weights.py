"""Bounded biharmonic weights on a reconstruction's points, from one of two operators.

"learned": the Laplacian network's L and M^-1 predicted from the points alone (the paper's
method). "marching_cubes": the reconstruction's own surface tetrahedralized by fTetWild with
libigl's cotangent L and barycentric masses, as the reconstruction baselines of the benchmark
(the paper's comparison, its Figure 1 and Table 3). Each source is split into the operator
(`prepare`) and the per-handle-set BBW solve, so callers can time the two.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipelines.deform.bbw import handle_part_weights
from pipelines.deform.handles import handle_regions
from pipelines.evaluation.baselines.reconstruction import surface_tets
from pipelines.evaluation.methods import SolverSettings, WeightSolver
from pipelines.inference.predict import InferenceSettings, learned_energy
from pipelines.laplacian.network import LaplacianNet
from schemas.conventions import to_unit_sphere

if TYPE_CHECKING:
    from pipelines.reconstruction.reconstruct import Reconstruction

LEARNED, MARCHING_CUBES = "learned", "marching_cubes"
WEIGHT_SOURCES = (LEARNED, MARCHING_CUBES)


def learned_solver(recon: Reconstruction, model: LaplacianNet, inference: InferenceSettings,
                   settings: SolverSettings, pin: int = 1) -> WeightSolver:
    """BBW on A = L M^-1 L + eps I predicted by the network for the reconstructed points
    (normalized to the unit sphere, the frame it was trained in); points in parts of A that
    hold no handle (floating debris) get zero weights, as the marching-cubes solver's do.
    Each handle pins the `pin` points nearest it (see `handle_regions`)."""
    A = learned_energy(model, to_unit_sphere(recon.points)[0], inference, settings.eps)

    def solve(handles: np.ndarray) -> np.ndarray:
        regions = handle_regions(recon.points, recon.points[handles], pin)
        return handle_part_weights(A, handles, settings.tol, settings.max_iter,
                                   settings.workers, regions=regions)
    return solve


def marching_cubes_solver(recon: Reconstruction, settings: SolverSettings,
                          cache_dir: Path | None = None, pin: int = 1) -> WeightSolver:
    """BBW on the tet mesh of the reconstruction's marching-cubes surface (fTetWild + libigl),
    carried to its points by barycentric interpolation in their tets; each handle pins the
    `pin` tet vertices nearest it."""
    tets = surface_tets(recon.points, np.asarray(recon.mesh.vertices),
                        np.asarray(recon.mesh.faces), MARCHING_CUBES, settings.eps, cache_dir)
    return lambda handles: tets.weights(handles, settings.tol, settings.max_iter,
                                        settings.workers, pin)
