"""The layered reconstructor end to end on a render: its surface seen from the input camera is
the mask, every mask pixel has a front depth, and identity targets give the input back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from datagen.geometry.raycast import peel
from pipelines.evaluation.methods import SolverSettings
from pipelines.image.deformation import deform_image
from pipelines.image.ground_truth import image_scores
from pipelines.image.image_io import Picture
from pipelines.image.pixel_handles import PixelHandles
from pipelines.image.weights import marching_cubes_solver
from pipelines.reconstruction.data import decode_png
from pipelines.reconstruction.layered_model import LayeredModel
from pipelines.reconstruction.reconstruct import load_reconstructor, reconstruct


@pytest.fixture(scope="module")
def model(trained_layers: Path) -> LayeredModel:
    return load_reconstructor(trained_layers)


@pytest.fixture(scope="module")
def picture(render_dir: Path) -> Picture:
    """A view of the capsule cross, RGBA with its coverage as alpha."""
    rows = pq.read_table(sorted(render_dir.glob("*.parquet"))).to_pylist()
    row = next(r for r in rows if r["mesh_id"] == "capsules")
    image = np.dstack([decode_png(row["image_png"]), decode_png(row["mask_png"])])
    return Picture(image, image[..., 3] > 127)


def test_the_reconstruction_seen_from_the_input_is_the_mask(model, picture) -> None:
    assert isinstance(model, LayeredModel)
    recon = reconstruct(picture.image, None, model)
    assert recon.mesh.is_watertight and recon.mesh.volume > 0
    seen = peel(recon.mesh.vertices, recon.mesh.faces, recon.camera, 1).valid[0]
    # The surface is meshed on the 32 x 32 output grid: it meets the 64 x 64 mask up to
    # the silhouette's staircase.
    iou = (seen & picture.mask).sum() / (seen | picture.mask).sum()
    assert iou > 0.85
    assert np.isfinite(recon.front_depth[picture.mask]).all()
    assert np.isinf(recon.front_depth[~picture.mask]).all()
    colours = recon.surface_colours(recon.points)
    assert colours.shape == (len(recon.points), 3) and 0 <= colours.min() <= colours.max() <= 1


def test_identity_targets_give_the_render_back(model, picture, tmp_path: Path) -> None:
    recon = reconstruct(picture.image, None, model)
    rows, columns = np.nonzero(picture.mask)
    pick = np.linspace(0, len(rows) - 1, 4).astype(int)
    pixels = np.column_stack([columns[pick], rows[pick]]).astype(float)
    handles = PixelHandles(tmp_path / "h.txt", pixels, np.arange(1, 5))
    solver = lambda r: marching_cubes_solver(r, SolverSettings(workers=1), tmp_path)  # noqa: E731
    out = deform_image(picture, recon, handles, np.c_[pixels, np.zeros(4)], solver).frames[-1]
    scores = image_scores(out[..., :3], out[..., 3] > 127, picture.rgb, picture.mask)
    assert scores.mask_iou > 0.99
    assert np.abs(out[..., :3].astype(int) - picture.rgb)[picture.mask].max() <= 1
    assert np.abs(out[..., 3].astype(int) - picture.image[..., 3]).max() <= 1
