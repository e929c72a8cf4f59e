"""The image-space check on synthetic data, where the truth is known: the ground-truth mesh
deformed by its ground-truth weights (BBW on its own tet mesh's cotangent Laplacian) and drawn
with the same camera, against our deformed image: mask IoU, and PSNR and SSIM on the object.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from datagen.geometry import TetParams
from pipelines.evaluation.baselines.reconstruction import TETWILD, surface_tets
from pipelines.evaluation.methods import SolverSettings

GROUND_TRUTH = "ground_truth"


@dataclass(frozen=True)
class ImageScores:
    """Mask IoU, and PSNR (dB) and mean SSIM over the union of the two objects' pixels."""

    mask_iou: float
    psnr: float
    ssim: float


def image_scores(ours: np.ndarray, our_mask: np.ndarray, truth: np.ndarray,
                 true_mask: np.ndarray) -> ImageScores:
    """Compare two uint8 RGB images (H, W, 3) on their objects' masks (H, W bool).

    PSNR and SSIM are taken over the union of the masks, so a missing or extra part counts
    against the colours too; SSIM's map is computed on the whole image (7 x 7 windows) and
    averaged there. Identical images score IoU 1, PSNR inf and SSIM 1."""
    if ours.shape != truth.shape or our_mask.shape != true_mask.shape \
            or ours.shape[:2] != our_mask.shape:
        raise ValueError("images and masks must all have the same size")
    union = our_mask | true_mask
    if not union.any():
        raise ValueError("neither mask covers a pixel")
    iou = float((our_mask & true_mask).sum() / union.sum())
    with np.errstate(divide="ignore"):
        psnr = float(peak_signal_noise_ratio(truth[union], ours[union], data_range=255))
    _, ssim_map = structural_similarity(truth, ours, channel_axis=2, data_range=255, full=True)
    return ImageScores(iou, psnr, float(ssim_map[union].mean()))


def ground_truth_weights(mesh: trimesh.Trimesh, handle_points: np.ndarray, queries: np.ndarray,
                         settings: SolverSettings, cache_dir: Path | None = None,
                         params: TetParams = TETWILD) -> np.ndarray:
    """Ground-truth weights [m, h] at query positions [m, 3]: BBW on the mesh's fTetWild tet
    mesh (`params`) with libigl's cotangent L and barycentric masses, each handle at the tet
    vertex nearest its point in `handle_points` [h, 3] (distinct, see `handle_vertices`),
    carried to the queries by barycentric interpolation in their containing (or nearest) tet.
    A failure of fTetWild or of BBW is a BaselineFailure of "ground_truth"."""
    handle_points = np.asarray(handle_points, dtype=np.float64)
    tets = surface_tets(np.vstack([handle_points, queries]), np.asarray(mesh.vertices),
                        np.asarray(mesh.faces), GROUND_TRUTH, settings.eps, cache_dir, params)
    weights = tets.weights(np.arange(len(handle_points)), settings.tol, settings.max_iter,
                           settings.workers)
    return weights[len(handle_points):]
