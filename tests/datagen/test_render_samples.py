"""Reconstructor samples and materials: occupancy against trimesh's containment, the point
mixture, and surface colours taken from the mesh's own texture or colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from datagen.geometry.errors import InputError
from datagen.geometry.meshes import load_mesh
from datagen.render.backends.base import smooth_normals
from datagen.render.materials import AlbedoRanges, mesh_material, own_material, random_albedo
from datagen.render.samples import (
    NEAR_SURFACE,
    SPHERE_CUBE,
    UNIFORM,
    SampleRanges,
    recon_samples,
)
from schemas.conventions import unit_sphere
from tests.fixtures.meshes import capsule_union, split_sphere

RANGES = SampleRanges(query_points=6000, surface_points=3000)


def samples_of(mesh: trimesh.Trimesh, seed: int = 0, ranges: SampleRanges = RANGES):
    material = mesh_material(mesh, np.random.default_rng(seed), AlbedoRanges())
    _, radius = unit_sphere(mesh.vertices)
    return recon_samples(mesh, smooth_normals(mesh), material, radius,
                         np.random.default_rng(seed), ranges)


def test_occupancy_agrees_with_trimesh_containment() -> None:
    mesh = capsule_union()
    assert mesh.is_watertight
    samples = samples_of(mesh, ranges=SampleRanges(query_points=3000, surface_points=10))
    contained = mesh.contains(samples.query_points)
    assert (samples.occupancy == contained).mean() >= 0.995
    _, distance, _ = trimesh.proximity.closest_point(mesh, samples.query_points)
    away = distance > 0.005
    assert (samples.occupancy[away] == contained[away]).all()
    assert 0.2 < samples.occupancy.mean() < 0.8


def test_query_points_mix_surface_offsets_and_the_padded_box() -> None:
    mesh = capsule_union()
    samples = samples_of(mesh, ranges=SampleRanges(query_points=6000, surface_points=3000,
                                                   uniform_region="bbox"))
    _, radius = unit_sphere(mesh.vertices)
    kinds = samples.kind
    assert (kinds == UNIFORM).mean() == pytest.approx(RANGES.uniform_fraction, abs=1e-3)
    low, high = mesh.bounds
    pad = RANGES.bbox_padding * (high - low)
    uniform = samples.query_points[kinds == UNIFORM]
    assert (uniform >= low - pad).all() and (uniform <= high + pad).all()
    _, distance, _ = trimesh.proximity.closest_point(mesh, samples.query_points[kinds ==
                                                                                NEAR_SURFACE])
    # Offsets of scale sigma land at a median distance of about 0.67 sigma (half-normal along
    # the normal); the mixture of both sigmas sits between them.
    assert 0.67 * min(RANGES.sigmas) * radius < np.median(distance) < 0.67 * max(
        RANGES.sigmas) * radius
    surface, _, _ = trimesh.proximity.closest_point(mesh, samples.surface_points)
    np.testing.assert_allclose(surface, samples.surface_points, atol=1e-6)
    assert np.allclose(np.linalg.norm(samples.surface_normals, axis=1), 1.0, atol=1e-5)


def test_uniform_points_fill_the_cube_about_the_bounding_sphere() -> None:
    # A flat box: the bounding box is thin in z, the reconstructor's query cube is not.
    mesh = trimesh.creation.box(extents=(1.0, 0.6, 0.1))
    center, radius = unit_sphere(mesh.vertices)
    samples = samples_of(mesh)
    uniform = samples.kind == UNIFORM
    points = samples.query_points[uniform]
    assert (np.abs(points - center) <= SPHERE_CUBE * radius + 1e-9).all()
    beyond = np.abs(points[:, 2] - center[2]) > 0.5
    # (0.73 - 0.5) / 0.73 of the cube lies that far in z; the bounding box ends at 0.05.
    assert beyond.mean() > 0.25 and (samples.occupancy[uniform][beyond] == 0).all()
    with pytest.raises(ValueError, match="uniform region"):
        SampleRanges(uniform_region="everywhere")


def test_balanced_samples_are_half_inside_and_keep_the_mixture() -> None:
    mesh = capsule_union()
    ranges = SampleRanges(query_points=2000, surface_points=10, balanced=True)
    samples = samples_of(mesh, ranges=ranges)
    assert len(samples.query_points) == 2000
    assert samples.occupancy.mean() == pytest.approx(0.5, abs=1e-3)
    assert (samples.occupancy == mesh.contains(samples.query_points)).mean() >= 0.99
    assert 0 < (samples.kind == UNIFORM).sum() < (samples.kind == NEAR_SURFACE).sum()


def test_same_generator_same_samples() -> None:
    mesh = capsule_union()
    first, again, other = samples_of(mesh, 3), samples_of(mesh, 3), samples_of(mesh, 4)
    np.testing.assert_array_equal(first.query_points, again.query_points)
    np.testing.assert_array_equal(first.surface_rgb, again.surface_rgb)
    assert not np.array_equal(first.query_points, other.query_points)


def test_surface_colours_come_from_the_texture(tmp_path: Path) -> None:
    split_sphere().export(tmp_path / "split.glb")
    mesh = load_mesh(tmp_path / "split.glb")
    material = own_material(mesh)
    assert material is not None and material.kind == "texture"
    samples = samples_of(mesh)
    z = samples.surface_points[:, 2]
    red, blue = samples.surface_rgb[z > 0.1], samples.surface_rgb[z < -0.1]
    np.testing.assert_allclose(red.mean(axis=0), [1.0, 0.0, 0.0], atol=0.02)
    np.testing.assert_allclose(blue.mean(axis=0), [0.0, 0.0, 1.0], atol=0.02)


def test_vertex_colours_are_kept_and_interpolated(tmp_path: Path) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=2)
    colours = np.where(mesh.vertices[:, :1] > 0, [[0, 255, 0, 255]], [[255, 255, 0, 255]])
    mesh.visual.vertex_colors = colours.astype(np.uint8)
    mesh.export(tmp_path / "coloured.ply")
    loaded = load_mesh(tmp_path / "coloured.ply")
    assert own_material(loaded).kind == "vertex_colors"
    samples = samples_of(loaded)
    x = samples.surface_points[:, 0]
    np.testing.assert_allclose(samples.surface_rgb[x > 0.4].mean(axis=0), [0, 1, 0], atol=0.01)
    np.testing.assert_allclose(samples.surface_rgb[x < -0.4].mean(axis=0), [1, 1, 0], atol=0.01)


def test_meshes_without_colour_get_random_part_albedo() -> None:
    mesh = capsule_union()
    assert own_material(mesh) is None
    ranges = AlbedoRanges(parts=(3, 3))
    material = mesh_material(mesh, np.random.default_rng(0), ranges)
    assert material.kind == "random"
    assert len(np.unique(material.vertex_colors, axis=0)) == 3
    again = mesh_material(mesh, np.random.default_rng(0), ranges)
    np.testing.assert_array_equal(material.vertex_colors, again.vertex_colors)
    labels = np.where(mesh.vertices[:, 2] > 0, "torso", "leg")
    parts = random_albedo(mesh.vertices, np.random.default_rng(0), ranges, labels)
    for name in ("torso", "leg"):
        assert len(np.unique(parts.vertex_colors[labels == name], axis=0)) == 1


def test_a_surface_enclosing_no_volume_is_an_input_error() -> None:
    flat = trimesh.creation.box([1.0, 1.0, 0.0])
    with pytest.raises(InputError, match="encloses no volume") as caught:
        samples_of(flat)
    assert caught.value.step == "samples"
