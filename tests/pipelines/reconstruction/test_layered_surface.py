"""Occupancy from peeled layers: the layers ray-cast from two spheres in a row give back their
inside (against the analytic test), and the first pair covers exactly the mask."""

from __future__ import annotations

import numpy as np
import trimesh

from datagen.geometry.cameras import Camera, look_at, orthographic_K
from datagen.geometry.raycast import peel
from pipelines.reconstruction.crop import from_ndc
from pipelines.reconstruction.layer_targets import metres_to_ndc
from pipelines.reconstruction.layered_surface import (
    PredictedLayers,
    inside_field,
    layered_surface,
)
from pipelines.reconstruction.metrics import inside

SIZE = 48
DISTANCE = 3.0
CENTRES = np.array([[0.0, -0.45, 0.0], [0.0, 0.55, 0.2]])
RADII = np.array([0.4, 0.35])


def _camera() -> Camera:
    """Orthographic, on -y looking at the origin, z up; the image spans +-1 (the crop frame's
    units are then metres)."""
    return Camera("orthographic", SIZE, SIZE, orthographic_K(1.0, SIZE, SIZE),
                  look_at(np.array([0.0, -DISTANCE, 0.0]), np.zeros(3),
                          np.array([0.0, 0.0, 1.0])), 0.5, 6.0, -90.0, 0.0, DISTANCE, 1.0,
                  np.zeros(3), half_height=1.0)


def _layers() -> tuple[PredictedLayers, Camera]:
    spheres = []
    for centre, radius in zip(CENTRES, RADII, strict=True):
        sphere = trimesh.creation.icosphere(5, radius)
        spheres.append(sphere.apply_translation(centre))
    scene = trimesh.util.concatenate(spheres)
    camera = _camera()
    peeled = peel(scene.vertices, scene.faces, camera, 4)
    depth = (peeled.depth.astype(np.float64) - DISTANCE) * metres_to_ndc(camera, DISTANCE)
    exists = peeled.valid.copy()
    # Entries and their exits exist together (a pair), as predict_layers decides them.
    exists[1::2] = exists[0::2]
    albedo = np.zeros((*depth.shape, 3))
    return PredictedLayers(np.where(exists, depth, 0.0), exists, albedo), camera


def _analytic_inside(points: np.ndarray) -> np.ndarray:
    distance = np.linalg.norm(points[:, None] - CENTRES[None], axis=2)
    return (distance < RADII[None]).any(axis=1)


def test_the_field_is_positive_exactly_between_entries_and_exits() -> None:
    layers, camera = _layers()
    voxel = 2.0 / SIZE
    z = np.arange(-40, 41) * voxel
    field = inside_field(layers, z)
    columns, rows, steps = np.meshgrid(np.arange(SIZE), np.arange(SIZE), np.arange(len(z)),
                                       indexing="ij")
    ndc = np.column_stack([(columns.ravel() + 0.5) * voxel - 1.0,
                           (rows.ravel() + 0.5) * voxel - 1.0, z[steps.ravel()]])
    world = from_ndc(ndc, camera, DISTANCE)
    truth = _analytic_inside(world).reshape(field.shape)
    # Sphere-mesh facets and the voxel grid disagree only within a voxel of the surface.
    distance = np.abs(np.linalg.norm(world[:, None] - CENTRES[None], axis=2) - RADII).min(1)
    away = distance.reshape(field.shape) > voxel
    assert ((field > 0) == truth)[away].all()
    assert truth.sum() > 1000


def test_the_surface_encloses_both_spheres_and_covers_the_mask() -> None:
    layers, camera = _layers()
    mesh = layered_surface(layers, camera, DISTANCE)
    assert mesh.is_watertight and mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 2
    expected = (4.0 / 3.0) * np.pi * (RADII ** 3).sum()
    assert abs(mesh.volume - expected) / expected < 0.1
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (4000, 3))
    agree = inside(mesh, points) == _analytic_inside(points)
    assert agree.mean() > 0.97
    # Seen from the camera the surface covers the pixels the first layer covers.
    seen = peel(mesh.vertices, mesh.faces, camera, 1).valid[0]
    mask = layers.exists[0]
    assert (seen == mask).mean() > 0.98
