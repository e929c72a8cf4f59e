"""Geometry consistency of real renders: the stored K and world-to-camera, applied to the mesh,
must agree with the mask, depth and normals each back end draws, for both projections."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.ndimage import map_coordinates

from datagen.geometry.cameras import (
    Camera,
    look_at,
    orthographic_K,
    perspective_K,
    project,
    to_camera,
    unproject,
    view_directions,
)
from datagen.render.backends.base import RenderMesh, RenderSettings, make_backend, smooth_normals
from datagen.render.camera_sampling import CameraRanges, sample_cameras
from datagen.render.lights import SH_CONSTANTS, Environment, LightRanges, sample_lights
from datagen.render.materials import SurfaceMaterial
from schemas.conventions import unit_sphere

BACKENDS = ("pyrender", "mitsuba")
PROJECTIONS = ("perspective", "orthographic")
SETTINGS = RenderSettings(spp=8, max_depth=2)
SIZE = 96


def lopsided() -> trimesh.Trimesh:
    """A watertight solid with no symmetry: a ball with an arm and a head, fused."""
    body = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    arm = trimesh.creation.capsule(height=0.6, radius=0.12, count=[16, 16])
    arm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    arm.apply_translation([0.55, 0.1, 0.15])
    head = trimesh.creation.icosphere(subdivisions=2, radius=0.22)
    head.apply_translation([-0.1, 0.05, 0.62])
    return trimesh.boolean.union([body, arm, head], engine="manifold")


def ambient(radiance: float) -> Environment:
    sh = np.zeros((9, 3))
    sh[0] = radiance / SH_CONSTANTS[0]
    return Environment("ambient", sh)


def polygon_area_centroid(corners: np.ndarray) -> tuple[float, np.ndarray]:
    """Area and area centroid of a simple polygon given in order (shoelace formula)."""
    x, y = corners[:, 0], corners[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2.0
    centroid = np.array([((x + np.roll(x, -1)) * cross).sum(),
                         ((y + np.roll(y, -1)) * cross).sum()]) / (6.0 * area)
    return abs(area), centroid


def grey(mesh: trimesh.Trimesh) -> RenderMesh:
    colours = np.full((len(mesh.vertices), 3), 0.6, dtype=np.float32)
    return RenderMesh.from_trimesh(mesh, SurfaceMaterial("random", vertex_colors=colours))


@pytest.fixture(scope="module")
def shape() -> trimesh.Trimesh:
    return lopsided()


@pytest.fixture(scope="module", params=[(b, p) for b in BACKENDS for p in PROJECTIONS],
                ids=lambda case: f"{case[0]}-{case[1]}")
def renders(request: pytest.FixtureRequest, shape: trimesh.Trimesh) -> list:
    """Three random views of the lopsided solid, one back end, one projection."""
    name, projection = request.param
    center, radius = unit_sphere(shape.vertices)
    rng = np.random.default_rng(7)
    cameras = sample_cameras(rng, center, radius, 3, SIZE, SIZE,
                             CameraRanges(projection=projection, elevation_deg=(-60.0, 60.0)))
    backend = make_backend(name, SETTINGS)
    backend.load(grey(shape))
    return [(camera, backend.render(camera, *sample_lights(rng, center, radius, camera,
                                                           LightRanges()), seed=1))
            for camera in cameras]


def interior(alpha: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Points whose four surrounding pixels are all fully covered."""
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (u0 >= 0) & (v0 >= 0) & (u0 < alpha.shape[1] - 1) & (v0 < alpha.shape[0] - 1)
    full = np.zeros(len(uv), dtype=bool)
    u0, v0 = u0[inside], v0[inside]
    full[inside] = ((alpha[v0, u0] == 255) & (alpha[v0 + 1, u0] == 255)
                    & (alpha[v0, u0 + 1] == 255) & (alpha[v0 + 1, u0 + 1] == 255))
    return full


def visible(mesh: trimesh.Trimesh, points: np.ndarray, camera: Camera) -> np.ndarray:
    """Whether the first surface hit on the camera ray through each point is the point."""
    local = to_camera(points, camera)
    if camera.projection == "perspective":
        origins_local = np.zeros_like(local)
    else:
        origins_local = local * [1.0, 1.0, 0.0]
    rotation, translation = camera.rotation, camera.world_to_camera[:3, 3]
    origins = (origins_local - translation) @ rotation
    directions = points - origins
    reach = np.linalg.norm(directions, axis=1)
    directions /= reach[:, None]
    hits, rays, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    first = np.full(len(points), np.inf)
    first[rays] = np.linalg.norm(hits - origins[rays], axis=1)
    return first >= reach - 1e-4 * reach


def test_vertices_land_in_the_mask(renders: list, shape: trimesh.Trimesh) -> None:
    for camera, image in renders:
        uv, depth = project(shape.vertices, camera)
        assert (depth > 0).all()
        coverage = map_coordinates(image.alpha.astype(float), [uv[:, 1], uv[:, 0]], order=1)
        assert (coverage > 0).mean() >= 0.99
        nearest = image.alpha[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
        assert (nearest > 0).mean() >= 0.95
        assert ((image.alpha > 0) == (image.depth > 0)).all()


def test_stored_depth_matches_visible_vertices(renders: list, shape: trimesh.Trimesh) -> None:
    """Tolerances are in pixel footprints (metres per pixel at the vertex): a pixel centre lies
    within 0.71 pixels of a vertex, where a surface tilted by theta changes depth by up to
    0.71 footprints / cos(theta)."""
    normals = smooth_normals(shape)
    for camera, image in renders:
        uv, depth = project(shape.vertices, camera)
        local = to_camera(shape.vertices, camera)
        facing = np.abs(np.einsum("ij,ij->i", normals @ camera.rotation.T,
                                  view_directions(local, camera)))
        seen = interior(image.alpha, uv) & visible(shape, shape.vertices, camera) & (facing > 0.3)
        assert seen.sum() > 100
        footprint = (depth if camera.projection == "perspective" else np.ones_like(depth)) \
            / camera.K[0, 0]
        u0, v0 = np.floor(uv[seen, 0]).astype(int), np.floor(uv[seen, 1]).astype(int)
        around = np.stack([image.depth[v0 + a, u0 + b] for a in (0, 1) for b in (0, 1)], axis=1)
        closest = np.abs(around - depth[seen, None]).min(axis=1)
        assert (closest <= 0.75 * footprint[seen] / facing[seen]).mean() >= 0.99
        bilinear = map_coordinates(image.depth.astype(float), [uv[seen, 1], uv[seen, 0]],
                                   order=1)
        assert np.median(np.abs(bilinear - depth[seen]) / footprint[seen]) < 0.2


def test_lifted_depth_lies_on_the_surface_with_its_normal(renders: list,
                                                          shape: trimesh.Trimesh) -> None:
    _, radius = unit_sphere(shape.vertices)
    normals = smooth_normals(shape)
    rng = np.random.default_rng(0)
    for camera, image in renders:
        rows, cols = np.nonzero(image.alpha == 255)
        pick = rng.choice(len(rows), size=min(400, len(rows)), replace=False)
        rows, cols = rows[pick], cols[pick]
        local = unproject(np.stack([cols, rows], axis=1).astype(float), image.depth[rows, cols],
                          camera)
        world = (local - camera.world_to_camera[:3, 3]) @ camera.rotation
        closest, distance, faces = trimesh.proximity.closest_point(shape, world)
        assert np.median(distance) < 0.002 * radius
        assert np.percentile(distance, 95) < 0.01 * radius
        weights = trimesh.triangles.points_to_barycentric(shape.triangles[faces], closest)
        expected = np.einsum("ij,ijk->ik", weights, normals[shape.faces[faces]])
        expected /= np.linalg.norm(expected, axis=1, keepdims=True)
        cosine = np.einsum("ij,ij->i", image.normals[rows, cols], expected @ camera.rotation.T)
        assert np.median(cosine) > 0.999
        assert np.percentile(cosine, 5) > 0.99


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize("projection", PROJECTIONS)
def test_a_card_covers_exactly_its_projected_area(name: str, projection: str) -> None:
    """Antialiased coverage integrates the projected footprint: its total and centroid pin the
    camera model to a small fraction of a pixel."""
    card = trimesh.creation.box([0.8, 0.5, 0.01])
    card.apply_translation([0.1, 0.05, 0.0])
    size = 64
    K = perspective_K(30.0, size, size) if projection == "perspective" else orthographic_K(
        0.8, size, size)
    w2c = look_at(np.array([0.3, -0.2, 3.0]), np.array([0.0, 0.1, 0.0]), np.array([0.0, 1, 0]))
    camera = Camera(projection, size, size, K, w2c, 1.0, 5.0, 0.0, 0.0, 3.0, 0.8, np.zeros(3))
    backend = make_backend(name, RenderSettings(spp=64, max_depth=2))
    backend.load(grey(card))
    image = backend.render(camera, [], ambient(1.0), seed=0)
    uv, _ = project(card.vertices[card.vertices[:, 2] > 0], camera)
    area, centroid = polygon_area_centroid(uv[np.argsort(np.arctan2(*(uv - uv.mean(0)).T[::-1]))])
    coverage = image.alpha / 255.0
    assert coverage.sum() == pytest.approx(area, rel=0.01)
    v, u = np.mgrid[0:size, 0:size]
    drawn = np.array([(coverage * u).sum(), (coverage * v).sum()]) / coverage.sum()
    np.testing.assert_allclose(drawn, centroid, atol=0.1)
