"""The crop and its frame: one convention for renders and user images, checked against the
camera maths and against the renders themselves."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh
from scipy.ndimage import map_coordinates

from datagen.geometry.cameras import project
from datagen.render.camera_sampling import CameraRanges, sample_cameras
from pipelines.reconstruction.crop import (
    CropBox,
    crop_box,
    crop_camera,
    crop_image,
    framing_camera,
    from_ndc,
    to_ndc,
)
from pipelines.reconstruction.data import SAMPLE_COLUMNS, camera_from_row, view_input
from pipelines.reconstruction.evaluate import in_view_frame
from tests.pipelines.reconstruction.conftest import TINY_MODEL


def cameras(projection: str, seed: int = 0):
    return sample_cameras(np.random.default_rng(seed), np.zeros(3), 1.0, 4, 96, 80,
                          CameraRanges(projection=projection))


def test_crop_box_is_a_square_centred_on_the_mask() -> None:
    mask = np.zeros((50, 60), dtype=bool)
    mask[10:30, 20:24] = True
    box = crop_box(mask, margin=0.5)
    assert box.side == 30
    assert (box.x0 + box.side / 2, box.y0 + box.side / 2) == pytest.approx((22, 20), abs=0.5)
    with pytest.raises(ValueError, match="empty"):
        crop_box(np.zeros((4, 4), dtype=bool))


def test_crop_image_moves_pixels_by_the_box_and_pads_outside() -> None:
    image = np.zeros((40, 30, 3), dtype=np.uint8)
    image[5, 7] = 255
    box = CropBox(x0=-3, y0=2, side=20)
    out = crop_image(image, box, 20)
    assert out.shape == (20, 20, 3)
    assert np.argwhere(out[..., 0] == 255).tolist() == [[3, 10]]
    doubled = crop_image(image[..., 0].astype(np.float32), box, 40)
    row, col = np.unravel_index(np.argmax(doubled), doubled.shape)
    assert (row, col) in {(6, 20), (6, 21), (7, 20), (7, 21)}


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_cropped_camera_projects_where_the_crop_moves_pixels(projection: str) -> None:
    points = np.random.default_rng(1).uniform(-0.5, 0.5, (200, 3))
    box = CropBox(x0=11, y0=-4, side=57)
    for camera in cameras(projection):
        pixels, depth = project(points, camera)
        cropped_pixels, cropped_depth = project(points, crop_camera(camera, box, 128))
        scale = 128 / box.side
        expected = (pixels - [box.x0, box.y0] + 0.5) * scale - 0.5
        np.testing.assert_allclose(cropped_pixels, expected, atol=1e-9)
        np.testing.assert_allclose(cropped_depth, depth)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_normalized_frame_round_trips_and_is_isotropic(projection: str) -> None:
    points = np.random.default_rng(2).uniform(-0.5, 0.5, (200, 3))
    box = CropBox(x0=5, y0=0, side=70)
    for camera in cameras(projection):
        cropped = crop_camera(camera, box, 64)
        ndc = to_ndc(points, cropped, camera.distance)
        np.testing.assert_allclose(from_ndc(ndc, cropped, camera.distance), points, atol=1e-9)
        if projection == "orthographic":
            distances = np.linalg.norm(points[1:] - points[:-1], axis=1)
            ratio = np.linalg.norm(ndc[1:] - ndc[:-1], axis=1) / distances
            np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)


def test_framing_camera_frame_is_the_crop_frame_turned_z_up() -> None:
    box = CropBox(x0=30, y0=12, side=100)
    camera = framing_camera(160, 150, box)
    points = np.random.default_rng(3).uniform(-1, 1, (50, 3))
    ndc = to_ndc(points, crop_camera(camera, box, 256), camera.distance)
    np.testing.assert_allclose(ndc, points[:, [0, 2, 1]] * [1, -1, 1], atol=1e-12)
    pixels, depth = project(points, camera)
    np.testing.assert_allclose(pixels, (ndc[:, :2] + 1) * box.side / 2 + [box.x0, box.y0] - 0.5,
                               atol=1e-9)
    assert (depth > 0).all()


def _view_and_samples(render_dir):
    view = pq.read_table(sorted(render_dir.glob("*.parquet"))[0]).to_pylist()[0]
    samples_dir = render_dir.parent / "recon_samples"
    table = pq.read_table(sorted(samples_dir.glob("*.parquet")), columns=SAMPLE_COLUMNS)
    samples = next(r for r in table.to_pylist() if r["source_sha256"] == view["source_sha256"])
    return view, samples


@pytest.mark.parametrize("jitter", [0.0, 0.1])
def test_every_surface_point_of_a_render_lands_on_its_cropped_mask(render_dir, jitter) -> None:
    view, samples = _view_and_samples(render_dir)
    image, camera, cropped = view_input(view, 64, TINY_MODEL.crop_margin, jitter,
                                        np.random.default_rng(7))
    ndc = to_ndc(np.asarray(samples["surface_points"]), cropped, camera.distance)
    pixels = (ndc[:, :2] + 1) * 32 - 0.5
    coverage = map_coordinates(image[3], [pixels[:, 1], pixels[:, 0]], order=0)
    assert (coverage > 0.5).mean() >= 0.97
    assert np.abs(ndc[:, :2]).max() < 1.0 + jitter
    occupied = np.asarray(samples["query_points"])[np.asarray(samples["occupancy"]) > 0]
    assert np.abs(to_ndc(occupied, cropped, camera.distance)[:, 2]).max() < 1.0


def test_a_reconstruction_in_the_framing_frame_maps_back_to_the_mesh_frame(render_dir) -> None:
    view, _ = _view_and_samples(render_dir)
    camera = camera_from_row(view)
    mesh = trimesh.creation.icosphere(2, radius=0.4)
    mesh.apply_translation([0.1, -0.2, 0.05])
    box = CropBox(x0=6, y0=9, side=50)
    framing = framing_camera(64, 64, box)
    ndc = to_ndc(mesh.vertices, crop_camera(camera, box, 64), camera.distance)
    canonical = trimesh.Trimesh(from_ndc(ndc, crop_camera(framing, box, 64), framing.distance),
                                mesh.faces)
    np.testing.assert_allclose(project(canonical.vertices, framing)[0],
                               project(mesh.vertices, camera)[0], atol=1e-9)
    back = in_view_frame(canonical, view, framing, box, 64)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-9)
