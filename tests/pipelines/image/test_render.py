"""Colours of the deformed object: from the input where the rest pose showed a point, from the
texture where it was hidden."""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from datagen.geometry.cameras import orthographic_K
from pipelines.image.raster import rasterize
from pipelines.image.render import carry_weights, render_deformed
from tests.pipelines.image.conftest import Scene

MAGENTA = np.array([1.0, 0.0, 1.0])


def test_a_turned_object_shows_texture_where_it_was_hidden(scene: Scene) -> None:
    """Turned half a turn about the vertical axis, the cross shows its back: every pixel it
    covers was hidden in the input and takes the texture's colour."""
    mesh, camera = scene.recon.mesh, scene.recon.camera
    rest = np.asarray(mesh.vertices)
    turn = trimesh.transformations.rotation_matrix(np.pi, [0, 0, 1], point=rest.mean(axis=0))
    turned = trimesh.transform_points(rest, turn)
    rest_fragments = rasterize(rest, mesh.faces, camera)
    render = render_deformed(rest, turned, np.asarray(mesh.faces), camera, scene.picture.rgb,
                             scene.picture.mask, rest_fragments,
                             lambda points: np.tile(MAGENTA, (len(points), 1)))
    assert render.mask.sum() > 0.9 * scene.picture.mask.sum()
    assert render.hidden[render.mask].mean() > 0.97
    assert np.allclose(render.rgb[render.hidden], MAGENTA)
    same = render_deformed(rest, rest, np.asarray(mesh.faces), camera, scene.picture.rgb,
                           scene.picture.mask, rest_fragments,
                           lambda points: np.tile(MAGENTA, (len(points), 1)))
    assert same.hidden[same.mask].mean() < 0.01


def test_carried_weights_keep_unit_row_sums_and_follow_the_nearest_points() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3))
    weights = rng.random((200, 3))
    weights /= weights.sum(axis=1, keepdims=True)
    carried = carry_weights(points, weights, points[:10] + 1e-9)
    assert np.allclose(carried.sum(axis=1), 1.0)
    assert np.allclose(carried, weights[:10], atol=1e-6)


def test_an_object_larger_than_opencvs_remap_limit_reads_its_own_colours(scene: Scene) -> None:
    """A square filling a 256 x 256 image (65,536 pixels; OpenCV's remap stops at 32,767)."""
    camera = dataclasses.replace(scene.recon.camera, width=256, height=256,
                                 K=orthographic_K(0.5, 256, 256))
    square = np.array([[0.0, -1, -1], [0, 1, -1], [0, 1, 1], [0, -1, 1]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    image = np.random.default_rng(0).integers(0, 256, (256, 256, 3), dtype=np.uint8)
    rest_fragments = rasterize(square, faces, camera)
    render = render_deformed(square, square, faces, camera, image, rest_fragments.mask,
                             rest_fragments, lambda points: np.zeros((len(points), 3)))
    assert render.mask.all() and not render.hidden.any()
    assert np.array_equal(np.round(render.rgb * 255).astype(np.uint8), image)
