"""A Reconstruction made from a ground-truth mesh, and what image deformation tests need
around it: the mesh rendered by the repo's raster back end with an orthographic camera (flat
ambient light, so pixels are the albedo), its fast-preset tet vertices as the points, and a
freshly initialised Laplacian network."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from datagen.geometry import PRESETS, tetrahedralize
from datagen.render.backends.base import RenderMesh, RenderSettings, make_backend, smooth_normals
from datagen.render.cameras import Camera, look_at, orthographic_K, project
from datagen.render.lights import SH_CONSTANTS, Environment
from datagen.render.materials import SurfaceMaterial
from pipelines.image.image_io import Picture
from pipelines.image.render import HiddenColours, point_colours
from pipelines.laplacian.checkpoints import save_checkpoint
from pipelines.laplacian.network import LaplacianNet, ModelConfig
from pipelines.reconstruction.crop import crop_box
from pipelines.reconstruction.reconstruct import Reconstruction
from schemas.conventions import unit_sphere
from tests.fixtures.meshes import capsule_union

SIZE = 96
# Share of the image height the bounding sphere spans.
FILL = 0.8
TINY = ModelConfig(channels=(16, 16), blocks=(1, 1), share=4, head_widths=(16, 16))


def albedo(points: np.ndarray) -> np.ndarray:
    """A smooth colour field (sRGB in [0.15, 0.85]) so that moved pixels are recognizable."""
    return 0.5 + 0.35 * np.sin(4.0 * points[:, [1, 2, 0]] + np.array([0.0, 1.0, 2.0]))


def side_camera(mesh: trimesh.Trimesh, size: int = SIZE) -> Camera:
    """Orthographic camera on the +x axis looking at the mesh, z up: the capsule cross (in the
    y-z plane) shows all four arms."""
    center, radius = unit_sphere(mesh.vertices)
    distance = 3.0 * radius
    return Camera(projection="orthographic", width=size, height=size,
                  K=orthographic_K(radius / FILL, size, size),
                  world_to_camera=look_at(center + [distance, 0.0, 0.0], center,
                                          np.array([0.0, 0.0, 1.0])),
                  near=distance - 1.25 * radius, far=distance + 1.25 * radius, azimuth_deg=0.0,
                  elevation_deg=0.0, distance=distance, fill=FILL, target=center,
                  half_height=radius / FILL)


def render(vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray,
           camera: Camera) -> Picture:
    """The mesh drawn by the raster back end in flat ambient light: RGB and its alpha mask."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    material = SurfaceMaterial("random", vertex_colors=colours.astype(np.float32))
    backend = make_backend("pyrender", RenderSettings())
    backend.load(RenderMesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64),
                            smooth_normals(mesh), material))
    sh = np.zeros((9, 3))
    sh[0] = 1.0 / SH_CONSTANTS[0]
    view = backend.render(camera, [], Environment("ambient", sh), seed=0)
    return Picture(np.dstack([view.rgb, view.alpha]), view.alpha > 127)


@dataclass(frozen=True)
class Scene:
    """A ground-truth reconstruction, the picture of its mesh and the world points of the
    handles the tests use (front surface: arm tips and centre)."""

    recon: Reconstruction
    picture: Picture
    handle_points: np.ndarray

    def pixels(self, points: np.ndarray | None = None) -> np.ndarray:
        """Pixel (u, v) of world points (the handles by default), rounded to pixel centres."""
        uv, _ = project(self.handle_points if points is None else points, self.recon.camera)
        return np.round(uv)

    def hidden_colours(self) -> HiddenColours:
        """Colours of hidden parts from the nearest reconstructed point (no texture model)."""
        return point_colours(self.recon.points, self.recon.colors)


@pytest.fixture(scope="session")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    """The capsule cross as its own reconstruction (mesh = ground truth)."""
    mesh = capsule_union()
    camera = side_camera(mesh)
    picture = render(mesh.vertices, mesh.faces, albedo(mesh.vertices), camera)
    tets = tetrahedralize(mesh.vertices, mesh.faces, PRESETS["fast"],
                          tmp_path_factory.mktemp("image-tets"))
    points = np.asarray(tets.vertices, dtype=np.float64)
    recon = Reconstruction(mesh=mesh, points=points, colors=albedo(points), camera=camera,
                           mask=picture.mask, box=crop_box(picture.mask))
    front = 0.3
    handle_points = np.array([[front, 0.0, 0.65], [front, 0.0, -0.65], [front, 0.65, 0.0],
                              [front, -0.65, 0.0], [front, 0.0, 0.0]])
    return Scene(recon, picture, handle_points)


@pytest.fixture(scope="session")
def laplacian_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A freshly initialised (untrained) tiny Laplacian network, saved as `train` would."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("laplacian") / "fresh.pt"
    save_checkpoint(path, {"model_config": TINY.to_json(),
                           "model": LaplacianNet(TINY).state_dict()})
    return path
