"""The scene of the image deformation tests: the capsule cross as its own reconstruction
(`tests.fixtures.scenes`), its fast-preset tet vertices as the points, and freshly
initialised Laplacian and reconstructor networks."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from datagen.geometry import PRESETS, tetrahedralize
from datagen.geometry.cameras import project
from pipelines.image.image_io import Picture
from pipelines.image.render import HiddenColours, point_colours
from pipelines.laplacian.network import ModelConfig
from pipelines.reconstruction.checkpoints import save_recon_checkpoint
from pipelines.reconstruction.config import ReconModelConfig
from pipelines.reconstruction.model import ReconModel
from pipelines.reconstruction.reconstruct import Reconstruction
from tests.fixtures.meshes import capsule_union
from tests.fixtures.scenes import (
    fresh_laplacian_checkpoint,
    ground_truth_reconstruction,
    render,
    side_camera,
)

SIZE = 96
TINY = ModelConfig(channels=(16, 16), blocks=(1, 1), share=4, head_widths=(16, 16))
TINY_RECON = ReconModelConfig(image_size=32, stem_channels=8, channels=8, stacks=1, depth=1,
                              feature_dim=8, mlp_widths=(16,), texture_channels=8,
                              texture_feature_dim=8, texture_mlp_widths=(16,))
# The camera's axis: the capsule cross lies in the y-z plane, so all four arms show.
AXIS = np.array([1.0, 0.0, 0.0])


def albedo(points: np.ndarray) -> np.ndarray:
    """A smooth colour field (sRGB in [0.15, 0.85]) so that moved pixels are recognizable."""
    return 0.5 + 0.35 * np.sin(4.0 * points[:, [1, 2, 0]] + np.array([0.0, 1.0, 2.0]))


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
    """The capsule cross (1.2k vertices) at 96 x 96, its ~1.3k tet vertices as the points."""
    mesh = capsule_union()
    camera = side_camera(mesh, SIZE, AXIS)
    picture = render(mesh.vertices, mesh.faces, albedo(mesh.vertices), camera)
    tets = tetrahedralize(mesh.vertices, mesh.faces, PRESETS["fast"],
                          tmp_path_factory.mktemp("image-tets"))
    recon = ground_truth_reconstruction(mesh, tets.vertices, albedo(tets.vertices), camera,
                                        picture)
    front = 0.3
    handle_points = np.array([[front, 0.0, 0.65], [front, 0.0, -0.65], [front, 0.65, 0.0],
                              [front, -0.65, 0.0], [front, 0.0, 0.0]])
    return Scene(recon, picture, handle_points)


@pytest.fixture(scope="session")
def laplacian_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A freshly initialised (untrained) tiny Laplacian network."""
    return fresh_laplacian_checkpoint(tmp_path_factory.mktemp("laplacian") / "fresh.pt", TINY,
                                      seed=0)


@pytest.fixture(scope="session")
def recon_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A freshly initialised tiny reconstructor, saved as `train recon` would."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("recon") / "fresh.pt"
    save_recon_checkpoint(path, {"model_config": TINY_RECON.to_json(),
                                 "model": ReconModel(TINY_RECON).state_dict()})
    return path
