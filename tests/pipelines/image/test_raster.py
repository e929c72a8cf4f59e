"""The NumPy rasterizer: coverage, depth and barycentric coordinates at pixel centres, for
both camera models, and agreement with the OpenGL back end's coverage."""

from __future__ import annotations

import dataclasses

import numpy as np

from datagen.geometry.cameras import perspective_K, project, unproject
from pipelines.image.raster import rasterize
from tests.fixtures.meshes import capsule_union
from tests.fixtures.scenes import render, side_camera
from tests.pipelines.image.conftest import AXIS, SIZE, albedo

QUAD = np.array([[0, 1, 2], [0, 2, 3]])


def _quad(x: float, half: float) -> np.ndarray:
    """A square facing the +x camera at height x, half side `half`, in the y-z plane."""
    return np.array([[x, -half, -half], [x, half, -half], [x, half, half], [x, -half, half]])


def test_a_square_covers_its_pixels_at_its_depth() -> None:
    mesh = capsule_union()
    camera = side_camera(mesh, SIZE, AXIS)
    vertices = _quad(0.2, 0.5)
    fragments = rasterize(vertices, QUAD, camera)
    uv, depth = project(vertices, camera)
    side = np.ptp(uv[:, 0])
    assert abs(fragments.mask.sum() - side ** 2) <= 4 * side + 4
    assert np.allclose(fragments.depth[fragments.mask], depth[0])
    rows, columns = np.nonzero(fragments.mask)
    corners = uv[QUAD[fragments.face[rows, columns]]]
    centres = np.einsum("nc,ncd->nd", fragments.barycentric[rows, columns], corners)
    assert np.allclose(centres, np.c_[columns, rows])
    assert np.isinf(fragments.depth[~fragments.mask]).all()
    assert (fragments.face[~fragments.mask] == -1).all()


def test_the_nearer_surface_wins() -> None:
    camera = side_camera(capsule_union(), SIZE, AXIS)
    far, near = _quad(-0.3, 0.6), _quad(0.3, 0.3)
    fragments = rasterize(np.vstack([far, near]), np.vstack([QUAD, QUAD + 4]), camera)
    inner = fragments.face >= 2
    assert inner.any() and (fragments.face[fragments.mask & ~inner] < 2).all()
    assert np.allclose(fragments.depth[inner], camera.distance - 0.3)
    assert np.allclose(fragments.depth[fragments.mask & ~inner], camera.distance + 0.3)


def test_perspective_depth_and_barycentrics_are_perspective_correct() -> None:
    ortho = side_camera(capsule_union(), SIZE, AXIS)
    camera = dataclasses.replace(ortho, projection="perspective",
                                 K=perspective_K(40.0, SIZE, SIZE))
    tilted = _quad(0.0, 0.5) + np.array([[0.4, 0, 0], [-0.4, 0, 0], [-0.4, 0, 0], [0.4, 0, 0]])
    fragments = rasterize(tilted, QUAD, camera)
    rows, columns = np.nonzero(fragments.mask)
    seen = unproject(np.c_[columns, rows].astype(float), fragments.depth[rows, columns], camera)
    corners = tilted[QUAD[fragments.face[rows, columns]]]
    on_surface = np.einsum("nc,ncd->nd", fragments.barycentric[rows, columns], corners)
    world = (seen - camera.world_to_camera[:3, 3]) @ camera.rotation
    assert len(rows) > 100 and np.abs(world - on_surface).max() < 1e-9


def test_coverage_agrees_with_the_opengl_back_end() -> None:
    mesh = capsule_union()
    camera = side_camera(mesh, SIZE, AXIS)
    ours = rasterize(mesh.vertices, mesh.faces, camera).mask
    theirs = render(mesh.vertices, mesh.faces, albedo(mesh.vertices), camera).mask
    # Measured: 12 of 9,216 pixels differ (silhouette pixels near 50% coverage).
    assert (ours != theirs).sum() <= 0.01 * ours.sum()
