"""The carved Laplacian as a method of the deformation benchmark (`popout evaluate
--carving`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from scipy import sparse

from pipelines.carving.classifier import CarvingNet, load_carving
from pipelines.carving.laplacian import carved_laplacian
from pipelines.evaluation.methods import EnergyMethod, SolverSettings
from pipelines.evaluation.shapes import EvalShape
from pipelines.inference.assemble import energy_matrix


@dataclass(frozen=True)
class CarvedEnergy:
    """A from the cotangent L and lumped masses of the Delaunay tets the classifier keeps (a
    frozen dataclass, so that it pickles into `evaluate --workers N`'s processes)."""

    model: CarvingNet
    eps: float

    def __call__(self, shape: EvalShape) -> sparse.csr_array:
        L, mass = carved_laplacian(shape.points, self.model)
        return energy_matrix(L, 1.0 / mass, self.eps)


def carving_method(checkpoint: Path,
                   settings: SolverSettings) -> EnergyMethod:
    """BBW on the A of the points' Delaunay tets that a trained carving classifier keeps."""
    return EnergyMethod(CarvedEnergy(load_carving(checkpoint), settings.eps), settings)
