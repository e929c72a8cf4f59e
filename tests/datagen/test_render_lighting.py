"""The light model: SH maths, light units, and the two back ends agreeing pixel by pixel where
they must (a convex shape has no shadows or interreflections) and differing where they should."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from datagen.geometry.cameras import Camera, look_at, perspective_K, project
from datagen.geometry.sphere import fibonacci_sphere
from datagen.render.backends.base import RenderMesh, RenderSettings, make_backend
from datagen.render.camera_sampling import CameraRanges, sample_cameras
from datagen.render.lights import (
    SH_CONSTANTS,
    Environment,
    Light,
    LightRanges,
    irradiance,
    sample_environment,
    sample_lights,
)
from datagen.render.materials import SurfaceMaterial, own_material, srgb_to_linear
from tests.fixtures.meshes import split_sphere

SIZE = 64
SETTINGS = RenderSettings(spp=64, max_depth=2)


def ambient(radiance: float) -> Environment:
    sh = np.zeros((9, 3))
    sh[0] = radiance / SH_CONSTANTS[0]
    return Environment("ambient", sh)


def light(kind: str, toward: list[float], size: float = 0.6) -> Light:
    direction = np.asarray(toward, dtype=float) / np.linalg.norm(toward)
    return Light(kind, np.array([1.0, 0.9, 0.8]), 3.0, -direction, 2.0 * direction, 2.0,
                 size if kind == "area" else 0.0)


def camera() -> Camera:
    return Camera("perspective", SIZE, SIZE, perspective_K(40.0, SIZE, SIZE),
                  look_at(np.array([2.0, -2.0, 0.5]), np.zeros(3), np.array([0.0, 0.0, 1.0])),
                  1.0, 6.0, 0.0, 0.0, 2.9, 0.8, np.zeros(3))


def uniform(mesh: trimesh.Trimesh, colour: list[float]) -> RenderMesh:
    colours = np.tile(np.asarray(colour, dtype=np.float32), (len(mesh.vertices), 1))
    return RenderMesh.from_trimesh(mesh, SurfaceMaterial("random", vertex_colors=colours))


def render_both(mesh: RenderMesh, view: Camera, lights: list[Light], environment: Environment
                ) -> dict:
    images = {}
    for name in ("pyrender", "mitsuba"):
        backend = make_backend(name, SETTINGS)
        backend.load(mesh)
        images[name] = backend.render(view, lights, environment, seed=3)
    return images


def test_sh_irradiance_is_the_cosine_weighted_integral_of_radiance() -> None:
    rng = np.random.default_rng(0)
    environment = Environment("sh", rng.normal(size=(9, 3)))
    directions = fibonacci_sphere(200_000)
    radiance = environment.radiance(directions)
    normals = fibonacci_sphere(7)
    cosine = np.clip(normals @ directions.T, 0.0, None)
    numeric = cosine @ radiance * (4.0 * np.pi / len(directions))
    np.testing.assert_allclose(environment.irradiance(normals), numeric, atol=2e-3)


def test_sampled_environments_are_never_negative() -> None:
    ranges = LightRanges(environment="mixed", sh_variation=3.0)
    kinds = set()
    for seed in range(40):
        environment = sample_environment(np.random.default_rng(seed), ranges)
        kinds.add(environment.kind)
        assert environment.radiance(fibonacci_sphere(5000)).min() >= -1e-9
        low, high = ranges.ambient
        # The mean over the sphere is the constant term alone.
        mean = environment.radiance(fibonacci_sphere(20000)).mean(axis=0)
        assert (mean <= high + 1e-3).all() and mean.max() >= low - 1e-3
        if environment.kind == "ambient":
            assert not environment.sh[1:].any()
    assert kinds == {"ambient", "sh"}


@pytest.mark.parametrize("kind", ["directional", "point", "area"])
def test_a_light_delivers_its_irradiance_at_the_centre(kind: str) -> None:
    source = light(kind, [0.3, -1.0, 0.6])
    facing = -source.direction[None]
    got = irradiance(np.zeros((1, 3)), facing, [source], ambient(0.0))[0]
    np.testing.assert_allclose(got, source.irradiance * source.colour, rtol=0.02)


def test_sampled_area_lights_stay_out_of_view() -> None:
    rng = np.random.default_rng(1)
    ranges = LightRanges(count=(3, 3), kinds=("area",), elevation_deg=(-30.0, 60.0))
    for view in sample_cameras(rng, np.zeros(3), 1.0, 30, SIZE, SIZE, CameraRanges()):
        lights, _ = sample_lights(rng, np.zeros(3), 1.0, view, ranges)
        for area in lights:
            uv, depth = project(area.grid(9), view)
            inside = (depth > 0) & (np.abs(uv - (SIZE - 1) / 2) < SIZE / 2).all(axis=1)
            assert not inside.any()


@pytest.mark.parametrize("case", ["ambient", "directional", "point", "area", "sh"])
def test_backends_agree_pixel_by_pixel_on_a_convex_shape(case: str) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    scenes = {
        "ambient": ([], ambient(0.7)),
        "directional": ([light("directional", [1.0, -0.5, 1.0])], ambient(0.05)),
        "point": ([light("point", [1.0, -1.0, 0.5])], ambient(0.05)),
        "area": ([light("area", [0.5, -1.0, 1.0])], ambient(0.05)),
        "sh": ([], sample_environment(np.random.default_rng(3),
                                      LightRanges(environment="sh", sh_variation=1.5))),
    }
    images = render_both(uniform(sphere, [0.8, 0.6, 0.4]), camera(), *scenes[case])
    raster, traced = images["pyrender"], images["mitsuba"]
    full = (raster.alpha == 255) & (traced.alpha == 255)
    assert full.sum() > 500
    difference = np.abs(raster.rgb.astype(int) - traced.rgb.astype(int))[full]
    assert np.median(difference) <= 1 and np.percentile(difference, 95) <= 3
    ratio = srgb_to_linear(traced.rgb[full] / 255).mean() / srgb_to_linear(
        raster.rgb[full] / 255).mean()
    assert ratio == pytest.approx(1.0, abs=0.02)


def test_both_backends_read_textures_the_right_way_up() -> None:
    """A sphere textured red above its equator and blue below, seen from the side (z up)."""
    sphere = split_sphere(subdivisions=4, size=64, top=(220, 30, 30), bottom=(30, 30, 220))
    material = own_material(sphere)
    assert material is not None and material.kind == "texture"
    images = render_both(RenderMesh.from_trimesh(sphere, material), camera(), [], ambient(1.0))
    for image in images.values():
        top, bottom = image.rgb[: SIZE // 2 - 4], image.rgb[SIZE // 2 + 4 :]
        covered_top = image.alpha[: SIZE // 2 - 4] == 255
        covered_bottom = image.alpha[SIZE // 2 + 4 :] == 255
        assert (top[covered_top, 0] > top[covered_top, 2] + 100).mean() > 0.95
        assert (bottom[covered_bottom, 2] > bottom[covered_bottom, 0] + 100).mean() > 0.95
    difference = np.abs(images["pyrender"].rgb.astype(int) - images["mitsuba"].rgb.astype(int))
    assert np.median(difference[(images["pyrender"].alpha == 255)]) <= 2


def test_only_the_path_tracer_casts_soft_shadows() -> None:
    """A ball hovering over a floor under an area light: the floor under the ball is dark in
    the path-traced image, lit in the rasterized one."""
    floor = trimesh.Trimesh([[-1.5, -1.5, 0.0], [1.5, -1.5, 0.0], [1.5, 1.5, 0.0],
                             [-1.5, 1.5, 0.0]], [[0, 1, 2], [0, 2, 3]])
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    ball.apply_translation([0.0, 0.0, 0.6])
    scene = trimesh.util.concatenate([floor, ball])
    overhead = light("area", [0.0, 0.0, 1.0], size=0.8)
    view = Camera("perspective", SIZE, SIZE, perspective_K(50.0, SIZE, SIZE),
                  look_at(np.array([0.0, -3.0, 2.0]), np.array([0.0, 0.0, 0.2]),
                          np.array([0.0, 0.0, 1.0])), 0.5, 8.0, 0.0, 0.0, 3.6, 0.8,
                  np.zeros(3))
    images = render_both(uniform(scene, [0.7, 0.7, 0.7]), view, [overhead], ambient(0.02))
    under, _ = project(np.array([[0.0, 0.0, 0.0], [1.1, 1.1, 0.0]]), view)
    shadow, lit = np.round(under).astype(int)
    raster, traced = images["pyrender"].rgb.mean(axis=2), images["mitsuba"].rgb.mean(axis=2)
    assert traced[shadow[1], shadow[0]] < 0.5 * raster[shadow[1], shadow[0]]
    assert traced[lit[1], lit[0]] == pytest.approx(raster[lit[1], lit[0]], rel=0.15)
