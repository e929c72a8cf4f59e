"""The image-space check: the scores, and the synthetic comparison against the ground-truth
mesh deformed by its ground-truth weights."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.evaluation.methods import SolverSettings
from pipelines.image.deformation import deform_image
from pipelines.image.ground_truth import image_scores
from pipelines.image.pixel_handles import PixelHandles, handle_displacements, lift_handles
from pipelines.image.weights import marching_cubes_solver
from tests.fixtures.scenes import ground_truth_deformation, render
from tests.pipelines.image.conftest import Scene, albedo

SETTINGS = SolverSettings(workers=1)


def test_scores_of_identical_and_shifted_images() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (48, 48, 3), dtype=np.uint8)
    mask = np.zeros((48, 48), bool)
    mask[10:30, 12:34] = True
    same = image_scores(image, mask, image, mask)
    assert same.mask_iou == 1.0 and same.psnr == np.inf and same.ssim == pytest.approx(1.0)
    shifted = image_scores(np.roll(image, 2, axis=1), np.roll(mask, 2, axis=1), image, mask)
    assert shifted.mask_iou == pytest.approx(20 * 20 / (20 * 24))
    assert shifted.psnr < 15 and shifted.ssim < 0.2
    with pytest.raises(ValueError, match="same size"):
        image_scores(image[:40], mask[:40], image, mask)


def test_marching_cubes_weights_match_the_ground_truth_deformation(scene: Scene,
                                                                   tmp_path) -> None:
    """The reconstruction is the ground-truth mesh, so our image (its own marching-cubes
    topology, tets of the same surface) must come close to the truth."""
    pixels = scene.pixels()
    targets = np.c_[pixels, np.zeros(len(pixels))]
    targets[0, 1] -= 10  # the top arm goes up, the right one to the right and away
    targets[2] += [6, 0, 8]
    handles = PixelHandles(tmp_path / "h.txt", pixels, np.arange(1, len(pixels) + 1))
    ours = deform_image(scene.picture, scene.recon, handles, targets,
                        lambda recon: marching_cubes_solver(recon, SETTINGS, tmp_path))
    recon = scene.recon
    indices, depths = lift_handles(handles, recon.front_depth, recon.camera, recon.points)
    moved = ground_truth_deformation(recon.mesh, recon.points[indices],
                                     handle_displacements(pixels, targets, depths,
                                                          recon.camera), SETTINGS, tmp_path)
    rest = np.asarray(recon.mesh.vertices)
    truth = render(moved, recon.mesh.faces, albedo(rest), recon.camera)
    scores = image_scores(ours.frames[-1][..., :3], ours.frames[-1][..., 3] > 0, truth.rgb,
                          truth.mask)
    assert np.abs(moved - rest).max() > 0.1
    # Measured: IoU 0.991, PSNR 26.2 dB, SSIM 0.973 (the truth's silhouette is anti-aliased,
    # ours is not; a fresh, untrained network's weights score alike on this simple shape).
    assert scores.mask_iou > 0.97 and scores.psnr > 23 and scores.ssim > 0.93
