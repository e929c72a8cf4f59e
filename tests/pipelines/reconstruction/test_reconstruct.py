"""`reconstruct` and `popout reconstruct`: the interface image deformation codes against."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
import trimesh
from PIL import Image

from datagen.geometry.cameras import project
from pipelines.cli import main as popout
from pipelines.reconstruction.data import decode_png
from pipelines.reconstruction.reconstruct import (
    encode_image,
    load_reconstructor,
    occupancy_grid,
    reconstruct,
    texture,
)


@pytest.fixture(scope="module")
def model(trained):
    return load_reconstructor(trained)


@pytest.fixture(scope="module")
def capsules_rgba(render_dir) -> np.ndarray:
    """A train view of the capsule cross as an RGBA image (alpha = coverage)."""
    rows = pq.read_table(sorted(render_dir.glob("*.parquet"))).to_pylist()
    row = next(r for r in rows if r["mesh_id"] == "capsules")
    return np.dstack([decode_png(row["image_png"]), decode_png(row["mask_png"])])


@pytest.fixture(scope="module")
def result(model, capsules_rgba):
    return reconstruct(capsules_rgba, None, model, resolution=32)


def test_reconstruction_fields_and_camera(result, capsules_rgba) -> None:
    assert result.mesh.is_watertight and result.mesh.volume > 0
    n = len(result.points)
    assert n > 50 and result.points.shape == (n, 3) and result.points.dtype == np.float64
    assert result.colors.shape == (n, 3)
    assert result.colors.min() >= 0 and result.colors.max() <= 1
    np.testing.assert_array_equal(result.mask, capsules_rgba[..., 3] > 127)
    # The surface projects into the image around the object, in front of the camera.
    pixels, depth = project(result.mesh.vertices, result.camera)
    rows, cols = np.nonzero(result.mask)
    box = result.box
    assert (depth > 0).all()
    assert (pixels >= [box.x0 - 1, box.y0 - 1]).all()
    assert (pixels <= [box.x0 + box.side, box.y0 + box.side]).all()
    inside = result.mask[np.clip(np.rint(pixels[:, 1]).astype(int), 0, 63),
                         np.clip(np.rint(pixels[:, 0]).astype(int), 0, 63)]
    assert inside.mean() > 0.5
    assert (rows.min(), cols.min()) >= (box.y0, box.x0)


def test_a_given_mask_replaces_alpha_and_missing_masks_are_one_line_errors(
        model, capsules_rgba, result) -> None:
    rgb = capsules_rgba[..., :3]
    mask = capsules_rgba[..., 3] > 127
    hidden = result.mesh.vertices[:5] * 0.5
    binary_alpha = np.dstack([rgb, mask.astype(np.uint8) * 255])
    np.testing.assert_allclose(texture(model, rgb, result.camera, hidden, mask=mask),
                               texture(model, binary_alpha, result.camera, hidden), atol=1e-6)
    with pytest.raises(ValueError, match="no alpha channel and no mask") as error:
        reconstruct(rgb, None, model)
    assert "\n" not in str(error.value)
    with pytest.raises(ValueError, match="uint8"):
        reconstruct(capsules_rgba.astype(np.float32), None, model)
    with pytest.raises(ValueError, match="the mask is"):
        reconstruct(rgb, mask[:10], model)
    with pytest.raises(ValueError, match="empty"):
        reconstruct(rgb, np.zeros_like(mask), model)


def test_coarse_to_fine_grid_agrees_with_the_dense_one(model, capsules_rgba) -> None:
    features, _, _ = encode_image(model, capsules_rgba, None)
    fine = occupancy_grid(model, features, 40)
    axis = np.linspace(-1, 1, 40)
    dense_points = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    with torch.no_grad():
        logits = model.occupancy_logits(features, torch.from_numpy(
            dense_points.astype(np.float32))[None])[-1, 0]
    dense = torch.sigmoid(logits).numpy().reshape(fine.shape)
    assert ((fine > 0.5) == (dense > 0.5)).mean() > 0.995


def test_popout_reconstruct_writes_coloured_plys(trained, capsules_rgba, tmp_path,
                                                 capsys) -> None:
    image = tmp_path / "capsules.png"
    Image.fromarray(capsules_rgba[..., :3]).save(image)
    Image.fromarray(capsules_rgba[..., 3]).save(tmp_path / "mask.png")
    cloud, surface = tmp_path / "cloud.ply", tmp_path / "mesh.ply"
    assert popout(["reconstruct", str(image), "--mask", str(tmp_path / "mask.png"),
                   "--out", str(cloud), "--mesh-out", str(surface), "--recon", str(trained),
                   "--resolution", "24"]) == 0
    points = trimesh.load(cloud)
    assert len(points.vertices) > 20 and points.colors.shape == (len(points.vertices), 4)
    assert len(trimesh.load(surface).faces) > 20
    assert popout(["reconstruct", str(image), "--out", str(cloud), "--recon",
                   str(trained)]) == 2
    assert "no alpha channel" in capsys.readouterr().err
    assert popout(["reconstruct", str(image), "--out", str(cloud), "--recon",
                   str(image)]) != 0
    error = capsys.readouterr().err.strip()
    assert "not a readable reconstructor checkpoint" in error and "\n" not in error
