"""The reconstruction baselines' normals point out of the shape, on a winged creature (flat
wings, fin and ears): on a cloud that fills its volume (its fTetWild vertices), where
propagating one orientation over the neighbour graph left a third of them inward, and on a
sample of its surface, where propagation had 20% inward."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from datagen.creatures.instance import make_instance
from datagen.creatures.registry import FAMILIES
from datagen.geometry import TetParams, tetrahedralize
from pipelines.evaluation.baselines.surfaces import oriented_normals

# Share of the boundary points whose normal must face the same way as the surface's.
OUTWARD = 0.9


@pytest.fixture(scope="module")
def winged() -> trimesh.Trimesh:
    """A posed winged creature (flat wings, fin and ears: thin parts) in the unit sphere."""
    instance = make_instance(FAMILIES["winged"], 1, 2, seed=7)
    mesh = trimesh.Trimesh(instance.poses[1].vertices, instance.rest.faces)
    centred = mesh.vertices - mesh.bounds.mean(axis=0)
    return trimesh.Trimesh(centred / np.linalg.norm(centred, axis=1).max(), mesh.faces)


def outward_share(mesh: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray,
                  within: float) -> float:
    """Share of the points within `within` of the surface whose normal faces outward."""
    _, distance, faces = trimesh.proximity.closest_point(mesh, points)
    near = distance < within
    facing = np.einsum("ij,ij->i", normals[near], mesh.face_normals[faces[near]])
    return float((facing > 0).mean())


def test_normals_of_a_volume_filling_cloud_point_outward(winged: trimesh.Trimesh,
                                                        tmp_path: Path) -> None:
    tet = tetrahedralize(winged.vertices, winged.faces,
                         TetParams(edge_length_fac=0.05, epsilon=1e-3), tmp_path)
    normals = oriented_normals(tet.vertices, fills_volume=True)
    assert outward_share(winged, tet.vertices, normals, 1e-3) >= OUTWARD


def test_normals_of_a_surface_sample_point_outward(winged: trimesh.Trimesh) -> None:
    points, _ = trimesh.sample.sample_surface(winged, 4000, seed=0)
    normals = oriented_normals(points, fills_volume=False)
    assert outward_share(winged, points, normals, 1e-6) >= OUTWARD
