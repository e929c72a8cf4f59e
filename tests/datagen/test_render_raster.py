"""The rasterizer's own machinery: its GLSL shading against the NumPy light model, back-face
culling only where it cannot show, and the OSMesa platform drawing what EGL draws."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from datagen.geometry.cameras import Camera, look_at, perspective_K, unproject, view_directions
from datagen.render.backends.base import RenderSettings
from datagen.render.backends.raster import RasterBackend, closed_and_outward
from datagen.render.lights import LightRanges, irradiance, sample_environment
from datagen.render.materials import linear_to_srgb, srgb_to_linear
from tests.datagen.test_render_geometry import lopsided
from tests.datagen.test_render_lighting import ambient, light, uniform

REPO = Path(__file__).resolve().parents[2]
SIZE = 64
ALBEDO = [0.8, 0.6, 0.4]
# Renders the lopsided solid from one camera and saves its buffers: run on another platform.
RENDER_SCRIPT = """
import sys
import numpy as np
from tests.datagen.test_render_raster import lopsided_view
np.savez(sys.argv[1], **lopsided_view())
"""


def view(eye: list[float], target: list[float] | None = None) -> Camera:
    target = np.zeros(3) if target is None else np.asarray(target, dtype=float)
    return Camera("perspective", SIZE, SIZE, perspective_K(40.0, SIZE, SIZE),
                  look_at(np.asarray(eye, dtype=float), target, np.array([0.0, 0.0, 1.0])),
                  1.0, 6.0, 0.0, 0.0, 2.9, 0.8, np.zeros(3))


def lopsided_view() -> dict[str, np.ndarray]:
    """The buffers of one lit view of the lopsided solid."""
    backend = RasterBackend(RenderSettings())
    backend.load(uniform(lopsided(), ALBEDO))
    image = backend.render(view([2.0, -2.0, 0.5]), [light("point", [1.0, -1.0, 0.5])],
                           ambient(0.1), seed=0)
    return {"rgb": image.rgb, "alpha": image.alpha, "depth": image.depth,
            "normals": image.normals}


def test_shading_is_the_light_model_at_every_covered_pixel() -> None:
    """Relit in NumPy from the returned depth and normals, every fully covered pixel gets the
    colour the shader wrote, for every kind of light and an SH environment."""
    environment = sample_environment(np.random.default_rng(3),
                                     LightRanges(environment="sh", sh_variation=1.5))
    lights = [light("directional", [1.0, -0.5, 1.0]), light("point", [1.0, -1.0, 0.5]),
              light("area", [0.5, -1.0, 1.0])]
    backend = RasterBackend(RenderSettings())
    backend.load(uniform(trimesh.creation.icosphere(subdivisions=4, radius=0.5), ALBEDO))
    camera = view([2.0, -2.0, 0.5])
    image = backend.render(camera, lights, environment, seed=0)
    rows, cols = np.nonzero(image.alpha == 255)
    assert len(rows) > 500
    points = unproject(np.stack([cols, rows], axis=1).astype(float), image.depth[rows, cols],
                       camera)
    world = (points - camera.world_to_camera[:3, 3]) @ camera.rotation
    normals = image.normals[rows, cols].astype(float) @ camera.rotation
    radiance = srgb_to_linear(np.array(ALBEDO)) / np.pi * irradiance(world, normals, lights,
                                                                     environment)
    expected = np.round(linear_to_srgb(radiance) * 255.0)
    assert np.abs(image.rgb[rows, cols] - expected).max() <= 1


def test_normals_face_the_camera_inside_an_open_box() -> None:
    """An open-topped box seen from above shows its inner walls and floor: back faces, drawn
    (an open surface is never culled) with normals turned toward the camera."""
    box = trimesh.creation.box([1.0, 1.0, 1.0])
    top = box.triangles_center[:, 2] > 0.49
    open_box = trimesh.Trimesh(box.vertices, box.faces[~top], process=False)
    assert closed_and_outward(box.vertices, box.faces)
    assert not closed_and_outward(open_box.vertices, open_box.faces)
    backend = RasterBackend(RenderSettings())
    backend.load(uniform(open_box, ALBEDO))
    camera = view([0.3, -0.4, 2.5])
    image = backend.render(camera, [], ambient(1.0), seed=0)
    rows, cols = np.nonzero(image.alpha == 255)
    points = unproject(np.stack([cols, rows], axis=1).astype(float), image.depth[rows, cols],
                       camera)
    facing = np.einsum("ij,ij->i", image.normals[rows, cols], view_directions(points, camera))
    assert (facing > 0).all()
    # The middle of the image sees the floor inside, at z = -0.5.
    middle = SIZE // 2
    centre = unproject(np.array([[middle, middle]], dtype=float),
                       image.depth[middle, middle, None], camera)
    world = (centre - camera.world_to_camera[:3, 3]) @ camera.rotation
    assert world[0, 2] == pytest.approx(-0.5, abs=0.01)


def test_closedness_needs_every_edge_once_each_way_and_outward_winding() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=2)
    assert closed_and_outward(sphere.vertices, sphere.faces)
    assert not closed_and_outward(sphere.vertices, sphere.faces[:, ::-1])
    assert not closed_and_outward(sphere.vertices, sphere.faces[1:])
    flipped = sphere.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not closed_and_outward(sphere.vertices, flipped)
    # A triangle soup (every corner its own vertex, as at UV seams) is joined by position.
    soup = sphere.vertices[sphere.faces].reshape(-1, 3)
    assert closed_and_outward(soup, np.arange(len(soup)).reshape(-1, 3))


def test_culling_back_faces_of_a_closed_mesh_changes_only_silhouette_ties() -> None:
    mesh = uniform(lopsided(), ALBEDO)
    backend = RasterBackend(RenderSettings())
    backend.load(mesh)
    assert backend.closed
    camera = view([2.0, -2.0, 0.5])
    lights = [light("point", [1.0, -1.0, 0.5])]
    culled = backend.render(camera, lights, ambient(0.1), seed=0)
    backend.closed = False
    drawn = backend.render(camera, lights, ambient(0.1), seed=0)
    assert (culled.alpha == drawn.alpha).all()
    changed = (np.abs(culled.rgb.astype(int) - drawn.rgb).max(axis=2) > 1) | (
        np.abs(culled.depth - drawn.depth) > 1e-4)
    assert changed.sum() <= 0.005 * (culled.alpha > 0).sum()


@pytest.mark.parametrize("platform", ["osmesa"])
def test_another_platform_draws_the_same_buffers(platform: str, tmp_path: Path) -> None:
    env = {**os.environ, "PYOPENGL_PLATFORM": platform}
    subprocess.run([sys.executable, "-c", RENDER_SCRIPT, str(tmp_path / "view.npz")],
                   cwd=REPO, env=env, check=True, capture_output=True)
    other, here = np.load(tmp_path / "view.npz"), lopsided_view()
    assert (other["alpha"] == here["alpha"]).all()
    assert np.abs(other["rgb"].astype(int) - here["rgb"]).max() <= 1
    np.testing.assert_allclose(other["depth"], here["depth"], atol=1e-5)
    np.testing.assert_allclose(other["normals"], here["normals"], atol=1e-5)
