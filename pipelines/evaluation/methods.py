"""The weight methods the benchmark compares, behind one interface.

A method's `prepare(shape)` does its per-shape work (predict or build an operator, reconstruct
a surface...) and returns a solver from handle indices to weights [n, h] on the shape's points.
Every method except the ground truth reads only `shape.points` (the reconstruction baselines
also read the input surface's vertices as a surface sample): the ground truth is the one allowed
to use the shape's tet-mesh L and masses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from scipy import sparse

from pipelines.deform.bbw import bbw_weights
from pipelines.evaluation.baselines.pointcloud import knn_graph_laplacian, nmlap, pcd_laplace
from pipelines.evaluation.baselines.reconstruction import reconstruct_tets
from pipelines.evaluation.baselines.surfaces import RECONSTRUCTIONS
from pipelines.evaluation.shapes import EvalShape, read_labels
from pipelines.inference.assemble import assemble_laplacian, energy_matrix
from pipelines.inference.predict import load_model, predict_pairs

WeightSolver = Callable[[np.ndarray], np.ndarray]
PointLaplacian = Callable[[np.ndarray], tuple[sparse.spmatrix, np.ndarray]]


class WeightMethod(Protocol):
    """Anything that turns a shape's points and handles into weights."""

    def prepare(self, shape: EvalShape) -> WeightSolver:
        """Per-shape work; returns handle indices [h] -> weights [n, h]."""


@dataclass(frozen=True)
class SolverSettings:
    """Settings of A = L M^-1 L + eps I and of the BBW solve, shared by every method.

    eps is relative to the mean diagonal of L M^-1 L (see `energy_matrix`). tol is the BBW
    tolerance in weight units (see `pipelines.bbw.solve_bbw`): 1e-5 leaves weights about
    1e-4 from igl.bbw's on a 4k-vertex body. workers is the number of BBW processes (None:
    one per CPU on large problems).
    """

    eps: float = 1e-8
    tol: float = 1e-5
    max_iter: int = 100
    workers: int | None = None

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ValueError("--bbw-workers must be at least 1")


@dataclass(frozen=True)
class EnergyMethod:
    """A method that gives an energy matrix A for a shape; its weights are BBW on A."""

    energy: Callable[[EvalShape], sparse.csr_array]
    settings: SolverSettings = SolverSettings()

    def prepare(self, shape: EvalShape) -> WeightSolver:
        A = self.energy(shape)
        return lambda handles: bbw_weights(A, handles, self.settings.tol,
                                           self.settings.max_iter, self.settings.workers)


def ground_truth_method(settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on the shape's ground-truth A from its tet-mesh L and masses (the reference)."""
    return EnergyMethod(lambda shape: energy_matrix(shape.L, 1.0 / shape.mass, settings.eps),
                        settings)


def learned_energy(model: torch.nn.Module, points: np.ndarray, eps: float
                   ) -> sparse.csr_array:
    """A = L M^-1 L + eps I from the network's L at KNN pairs and inverse masses."""
    knn, L_pairs, inv_mass = predict_pairs(model, points)
    L = assemble_laplacian(len(points), knn, L_pairs)
    return energy_matrix(L, inv_mass, eps)


def label_oracle_method(rule: str = "mutual",
                        settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on the A that the inference code assembles from the shape's stored labels at its
    KNN pairs: a perfect network's score, the floor that the assembly rule sets."""

    def energy(shape: EvalShape) -> sparse.csr_array:
        labels = read_labels(shape.ref)
        L = assemble_laplacian(len(shape.points), labels.knn, labels.L, rule)
        return energy_matrix(L, labels.inv_mass, settings.eps)

    return EnergyMethod(energy, settings)


def learned_method(checkpoint: Path, device: str = "cpu",
                   settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on the A the trained network predicts from the points alone."""
    model, _ = load_model(checkpoint, torch.device(device))
    return EnergyMethod(lambda shape: learned_energy(model, shape.points, settings.eps),
                        settings)


def laplacian_method(operator: PointLaplacian,
                     settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on A = L M^-1 L + eps I from a point-cloud Laplacian (L, mass) of the points."""

    def energy(shape: EvalShape) -> sparse.csr_array:
        L, mass = operator(shape.points)
        return energy_matrix(L, 1.0 / np.asarray(mass, dtype=np.float64), settings.eps)

    return EnergyMethod(energy, settings)


@dataclass(frozen=True)
class ReconstructionMethod:
    """Surface reconstruction -> fTetWild -> tet operators -> BBW, weights carried back to the
    points (`baselines.reconstruction.reconstruct_tets`).

    The reconstruction reads the shape's input surface vertices as an unoriented surface sample
    (normals are estimated, as for a scanned point cloud): the evaluated points fill the volume,
    and a surface reconstructor needs points on the surface. Reconstruction and
    tetrahedralization run once per shape, in `prepare`; the solver only solves BBW.
    """

    reconstruction: str
    settings: SolverSettings = SolverSettings()

    def prepare(self, shape: EvalShape) -> WeightSolver:
        tets = reconstruct_tets(shape.points, shape.surface.vertices, self.reconstruction,
                                self.settings.eps)
        return lambda handles: tets.weights(handles, self.settings.tol, self.settings.max_iter,
                                            self.settings.workers)


def _reconstruction(name: str) -> Callable[[SolverSettings], WeightMethod]:
    return lambda settings: ReconstructionMethod(name, settings)


# Baseline name -> factory of its method under shared solver settings.
BASELINES: dict[str, Callable[[SolverSettings], WeightMethod]] = {
    "nmlap": lambda settings: laplacian_method(nmlap, settings),
    "pcd_laplace": lambda settings: laplacian_method(pcd_laplace, settings),
    "knn_graph": lambda settings: laplacian_method(knn_graph_laplacian, settings),
    **{name: _reconstruction(name) for name in RECONSTRUCTIONS},
}
