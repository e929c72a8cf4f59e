"""Image deformation end to end on a ground-truth reconstruction: identity targets give the
input back, a common pixel offset moves the object by that offset, one handle moves one arm,
the motion runs from rest to target, and the uncovered background is inpainted."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipelines.evaluation.methods import SolverSettings
from pipelines.image.deformation import STAGES, deform_image
from pipelines.image.image_io import Picture
from pipelines.image.pixel_handles import PixelHandles
from pipelines.image.weights import LEARNED, MARCHING_CUBES, learned_solver, marching_cubes_solver
from pipelines.inference.predict import inference_settings, load_model
from tests.pipelines.image.conftest import Scene

SETTINGS = SolverSettings(workers=1)


@pytest.fixture(scope="module", params=[LEARNED, MARCHING_CUBES])
def solver(request: pytest.FixtureRequest, laplacian_checkpoint: Path,
           tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201 (a weight solver factory)
    """Each weight source: the fresh network's Laplacian, or the mesh's own tets."""
    if request.param == LEARNED:
        model, _ = load_model(laplacian_checkpoint)
        inference = inference_settings(laplacian_checkpoint)
        return lambda recon: learned_solver(recon, model, inference, SETTINGS)
    cache = tmp_path_factory.mktemp("mc-tets")
    return lambda recon: marching_cubes_solver(recon, SETTINGS, cache)


def _deform(scene: Scene, solver, targets: np.ndarray, picture: Picture | None = None,  # noqa: ANN001
            frames: int = 1):  # noqa: ANN202
    pixels = scene.pixels()
    handles = PixelHandles(Path("handles.txt"), pixels, np.arange(1, len(pixels) + 1))
    return deform_image(picture or scene.picture, scene.recon, handles, targets, solver,
                        frames)


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, columns = np.nonzero(mask)
    return np.array([columns.mean(), rows.mean()])


def test_identity_targets_give_back_the_input_on_the_object(scene: Scene, solver) -> None:  # noqa: ANN001
    pixels = scene.pixels()
    result = _deform(scene, solver, np.c_[pixels, np.zeros(len(pixels))])
    out, alpha = result.frames[-1], scene.picture.image[..., 3]
    # Every pixel of some coverage is a vertex of the front sheet at its own pixel centre:
    # colour and alpha come back exactly, the anti-aliased edge included.
    assert np.abs(out[..., :3].astype(int) - scene.picture.rgb)[alpha > 0].max() <= 1
    assert np.abs(out[..., 3].astype(int) - alpha).max() <= 1
    assert set(result.seconds) == set(STAGES)


def test_a_common_pixel_offset_moves_the_object_by_it(scene: Scene, solver) -> None:  # noqa: ANN001
    offset = np.array([5, -3])
    pixels = scene.pixels()
    result = _deform(scene, solver, np.c_[pixels + offset, np.zeros(len(pixels))])
    moved = result.frames[-1][..., 3] > 0
    rest = _deform(scene, solver, np.c_[pixels, np.zeros(len(pixels))]).frames[-1][..., 3] > 0
    shifted = np.roll(rest, tuple(offset[::-1]), axis=(0, 1))
    # Measured: centroid shift exactly (5, -3) and IoU 1 with the shifted rest mask.
    assert np.abs(_centroid(moved) - _centroid(rest) - offset).max() < 0.05
    assert (moved & shifted).sum() / (moved | shifted).sum() > 0.99
    rgb = np.roll(result.frames[-1][..., :3], tuple(-offset[::-1]), axis=(0, 1)).astype(int)
    assert np.abs(rgb - scene.picture.rgb)[rest & scene.picture.mask].max() <= 1


def test_one_handle_moves_its_arm_only(scene: Scene, solver) -> None:  # noqa: ANN001
    pixels = scene.pixels()
    targets = np.c_[pixels, np.zeros(len(pixels))]
    targets[0, 1] -= 8  # the top arm's handle goes 8 pixels up
    result = _deform(scene, solver, targets, frames=3)
    rows = [np.nonzero(frame[..., 3].any(axis=1))[0] for frame in result.frames]
    rest_rows = np.nonzero(scene.picture.mask.any(axis=1))[0]
    assert len(result.frames) == 3
    assert abs(rows[0][0] - rest_rows[0]) <= 1 and abs(rows[0][-1] - rest_rows[-1]) <= 1
    assert 6 <= rest_rows[0] - rows[-1][0] <= 9 and abs(rows[-1][-1] - rest_rows[-1]) <= 1
    assert 2 <= rest_rows[0] - rows[1][0] <= 5


def test_rgb_input_is_inpainted_where_the_object_left(scene: Scene, solver) -> None:  # noqa: ANN001
    """An RGB image with a mask gives RGB; the uncovered region takes the background's
    colours (a smooth gradient here)."""
    height, width = scene.picture.mask.shape
    gradient = np.linspace(40, 200, width)[None, :, None] * np.ones((height, 1, 3))
    background = np.round(gradient * [1.0, 0.8, 0.6]).astype(np.uint8)
    mask = scene.picture.mask
    rgb = np.where(mask[..., None], scene.picture.rgb, background)
    picture = Picture(rgb, mask, mask_given=True)
    pixels = scene.pixels()
    result = _deform(scene, solver, np.c_[pixels + [20, 0], np.zeros(len(pixels))], picture)
    out = result.frames[-1]
    assert out.shape == (height, width, 3)
    moved = np.roll(mask, 20, axis=1)
    left = mask & ~moved
    # Measured: mean error 6.8 grey levels, 99th percentile 23, max 26 on the 1,476
    # uncovered pixels (Telea's fill of a 20-pixel-wide strip of a horizontal gradient).
    error = np.abs(out.astype(int) - background)[left]
    assert left.sum() > 1000 and error.mean() < 10 and error.max() < 40
