"""The weight methods the benchmark compares, behind one interface.

A method's `prepare(shape)` does its per-shape work (predict or build an operator, reconstruct
a surface...) and returns a solver from handle indices to weights [n, h] on the shape's points.
Every method of the main comparison reads only `shape.points`; the oracle-surface
reconstructions and the attribution rows read more, say so in `given`, and are reported apart.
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
from pipelines.evaluation.baselines.delaunay import surface_delaunay_laplacian
from pipelines.evaluation.baselines.pointcloud import knn_graph_laplacian, nmlap, pcd_laplace
from pipelines.evaluation.baselines.reconstruction import reconstruct_tets
from pipelines.evaluation.baselines.surfaces import ORIENTATION, RECONSTRUCTIONS
from pipelines.evaluation.shapes import EvalShape, read_labels
from pipelines.inference.assemble import assemble_laplacian, energy_matrix
from pipelines.inference.predict import (
    InferenceSettings,
    assemble_prediction,
    inference_settings,
    learned_energy,
    load_model,
    predict_pairs,
)
from pipelines.laplacian.network import LaplacianNet

# Report groups: the fair comparison, the oracle-surface reconstructions, the error attribution.
MAIN, ORACLE_SURFACE, ATTRIBUTION = "main", "oracle_surface", "attribution"
POINTS = "the evaluated points"

WeightSolver = Callable[[np.ndarray], np.ndarray]
PointLaplacian = Callable[[np.ndarray], tuple[sparse.spmatrix, np.ndarray]]


class WeightMethod(Protocol):
    """Anything that turns a shape's points and handles into weights, and says what of the
    shape it reads (`given`), which table of the report it belongs to (`group`), and, when its
    weights may be cached, what besides the points, handles and solver settings they depend on
    (`cache_settings`)."""

    given: str
    group: str
    cacheable: bool

    @property
    def cache_settings(self) -> tuple:
        """Part of the cache key: change it when the method's computation changes."""

    def prepare(self, shape: EvalShape) -> WeightSolver:
        """Per-shape work; returns handle indices [h] -> weights [n, h]."""


@dataclass(frozen=True)
class SolverSettings:
    """Settings of A = L M^-1 L + eps I and of the BBW solve, shared by every method.

    eps is relative to the median diagonal of L M^-1 L (see `energy_matrix`). tol is the BBW
    tolerance in weight units (see `pipelines.deform.bbw.solve_bbw`): 1e-5 leaves weights about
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

    @property
    def result_key(self) -> tuple[float, float, int]:
        """The settings that change the weights (not the number of worker processes)."""
        return self.eps, self.tol, self.max_iter


@dataclass(frozen=True)
class EnergyMethod:
    """A method that gives an energy matrix A for a shape; its weights are BBW on A.

    `given` says, for the report, what the method reads of a shape; `group` which table it
    belongs to (`MAIN`, `ORACLE_SURFACE` or `ATTRIBUTION`); `cacheable` whether its weights are
    a function of the points, handles and settings alone (a baseline, not a network), so that
    `evaluate` may reuse them from a cache.
    """

    energy: Callable[[EvalShape], sparse.csr_array]
    settings: SolverSettings = SolverSettings()
    given: str = POINTS
    group: str = MAIN
    cacheable: bool = False

    @property
    def cache_settings(self) -> tuple:
        return (self.given,)

    def prepare(self, shape: EvalShape) -> WeightSolver:
        A = self.energy(shape)
        return lambda handles: bbw_weights(A, handles, self.settings.tol,
                                           self.settings.max_iter, self.settings.workers)


# The energies below are frozen dataclasses, not closures, so that a method pickles into the
# worker processes of `evaluate --workers N`.


@dataclass(frozen=True)
class GroundTruthEnergy:
    """A from the shape's tet-mesh L and masses."""

    eps: float

    def __call__(self, shape: EvalShape) -> sparse.csr_array:
        return energy_matrix(shape.L, 1.0 / shape.mass, self.eps)


@dataclass(frozen=True)
class LabelEnergy:
    """A from the shape's stored labels at its KNN pairs, assembled by `rule`."""

    rule: str
    eps: float

    def __call__(self, shape: EvalShape) -> sparse.csr_array:
        labels = read_labels(shape.ref)
        L = assemble_laplacian(len(shape.points), labels.knn, labels.L, self.rule)
        return energy_matrix(L, labels.inv_mass, self.eps)


@dataclass(frozen=True)
class LearnedEnergy:
    """A from the network's prediction for the points, assembled with `inference`."""

    model: LaplacianNet
    inference: InferenceSettings
    eps: float

    def __call__(self, shape: EvalShape) -> sparse.csr_array:
        return learned_energy(self.model, shape.points, self.inference, self.eps)


@dataclass(frozen=True)
class MixedEnergy:
    """A with one factor learned and the other from the stored labels: the learned L with
    the true M^-1 (`learned_L`), else the true L with the learned M^-1."""

    model: LaplacianNet
    inference: InferenceSettings
    eps: float
    learned_L: bool  # noqa: N815 (the L of the Laplacian)

    def __call__(self, shape: EvalShape) -> sparse.csr_array:
        labels = read_labels(shape.ref)
        predicted = predict_pairs(self.model, shape.points, rotations=self.inference.rotations)
        if self.learned_L:
            L = assemble_prediction(len(shape.points), predicted, self.inference)
            inv_mass = labels.inv_mass
        else:
            L = assemble_laplacian(len(shape.points), labels.knn, labels.L, self.inference.rule)
            inv_mass = predicted.inv_mass
        return energy_matrix(L, inv_mass, self.eps)


@dataclass(frozen=True)
class OperatorEnergy:
    """A from a point-cloud Laplacian (L, mass) of the points."""

    operator: PointLaplacian
    eps: float

    def __call__(self, shape: EvalShape) -> sparse.csr_array:
        L, mass = self.operator(shape.points)
        return energy_matrix(L, 1.0 / np.asarray(mass, dtype=np.float64), self.eps)


def ground_truth_method(settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on the shape's ground-truth A from its tet-mesh L and masses (the reference)."""
    return EnergyMethod(GroundTruthEnergy(settings.eps), settings,
                        "the ground-truth tet-mesh L and masses", ATTRIBUTION)


def label_oracle_method(rule: str = "union",
                        settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on the A that the inference code assembles from the shape's stored labels at its
    KNN pairs: a perfect network's score, the floor that the assembly rule sets."""
    return EnergyMethod(LabelEnergy(rule, settings.eps), settings,
                        f"ground-truth labels at the KNN pairs ({rule} rule)", ATTRIBUTION)


def learned_method(checkpoint: Path, device: str = "cpu",
                   settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on the A the trained network predicts from the points alone, assembled with the
    inference settings stored in the checkpoint."""
    model, _ = load_model(checkpoint, torch.device(device))
    return EnergyMethod(LearnedEnergy(model, inference_settings(checkpoint), settings.eps),
                        settings)


def attribution_methods(checkpoint: Path, device: str = "cpu",
                        settings: SolverSettings = SolverSettings()
                        ) -> dict[str, EnergyMethod]:
    """Rows that say where the learned method's error comes from: the assembly's floor
    (ground-truth labels), the learned L with the true M^-1, the true L with the learned M^-1.

    "True" here is the stored label at the KNN pairs, assembled by the same rule as the learned
    L, so each row changes one factor of A against the floor.
    """
    model, _ = load_model(checkpoint, torch.device(device))
    inference = inference_settings(checkpoint)
    return {
        "labels": label_oracle_method(inference.rule, settings),
        "learned_L+true_M": EnergyMethod(MixedEnergy(model, inference, settings.eps, True),
                                         settings, "the points; the stored inverse masses",
                                         ATTRIBUTION),
        "true_L+learned_M": EnergyMethod(MixedEnergy(model, inference, settings.eps, False),
                                         settings, "the points; the stored L labels",
                                         ATTRIBUTION),
    }


def laplacian_method(operator: PointLaplacian,
                     settings: SolverSettings = SolverSettings()) -> EnergyMethod:
    """BBW on A = L M^-1 L + eps I from a point-cloud Laplacian (L, mass) of the points."""
    return EnergyMethod(OperatorEnergy(operator, settings.eps), settings, cacheable=True)


@dataclass(frozen=True)
class ReconstructionMethod:
    """Surface reconstruction -> fTetWild -> tet operators -> BBW, weights carried back to the
    points (`baselines.reconstruction.reconstruct_tets`).

    The fair setting reconstructs from the evaluated points themselves, as the paper's
    baselines do from the cloud the method is given. `oracle_surface` instead reconstructs from
    the vertices of the exact input surface the ground truth was made from: an upper bound of
    the reconstruction baselines, reported in its own table and never mixed with the fair one.
    Reconstruction and tetrahedralization run once per shape, in `prepare`.
    """

    reconstruction: str
    settings: SolverSettings = SolverSettings()
    oracle_surface: bool = False

    @property
    def given(self) -> str:
        return "the exact input surface's vertices" if self.oracle_surface else POINTS

    @property
    def group(self) -> str:
        return ORACLE_SURFACE if self.oracle_surface else MAIN

    @property
    def cacheable(self) -> bool:
        return True

    @property
    def cache_settings(self) -> tuple:
        return self.given, ORIENTATION[not self.oracle_surface]

    def prepare(self, shape: EvalShape) -> WeightSolver:
        sample = shape.surface.vertices if self.oracle_surface else shape.points
        tets = reconstruct_tets(shape.points, sample, self.reconstruction,
                                fills_volume=not self.oracle_surface, eps=self.settings.eps)
        return lambda handles: tets.weights(handles, self.settings.tol, self.settings.max_iter,
                                            self.settings.workers)


def _reconstruction(name: str, oracle_surface: bool = False
                    ) -> Callable[[SolverSettings], WeightMethod]:
    return lambda settings: ReconstructionMethod(name, settings, oracle_surface)


# Baseline name -> factory of its method under shared solver settings; every one reads only
# the evaluated points.
BASELINES: dict[str, Callable[[SolverSettings], WeightMethod]] = {
    "nmlap": lambda settings: laplacian_method(nmlap, settings),
    "pcd_laplace": lambda settings: laplacian_method(pcd_laplace, settings),
    "knn_graph": lambda settings: laplacian_method(knn_graph_laplacian, settings),
    **{name: _reconstruction(name) for name in RECONSTRUCTIONS},
    "ball_pivoting_delaunay": lambda settings: laplacian_method(surface_delaunay_laplacian,
                                                                settings),
}
# The oracle-surface reconstructions (opt-in, reported apart).
ORACLE_SURFACE_BASELINES: dict[str, Callable[[SolverSettings], WeightMethod]] = {
    f"{name}@surface": _reconstruction(name, oracle_surface=True) for name in RECONSTRUCTIONS
}
