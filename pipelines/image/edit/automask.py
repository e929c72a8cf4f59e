"""An automatic object mask for images that come without alpha or mask: OpenCV's GrabCut,
seeded with everything near the border as background, on a copy scaled down for speed; the
page lets the user correct it with a brush before reconstructing."""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

# Share of the shorter side that is certainly background along every border.
BORDER = 0.05
# GrabCut runs on a copy whose longer side is at most this (its cost grows with the pixels).
WORK_SIDE = 384
ITERATIONS = 5


def grabcut_mask(rgb: np.ndarray, seed: int = 0) -> np.ndarray:
    """The object's mask (H, W) bool of an (H, W, 3) uint8 image: GrabCut from a rectangle
    BORDER inside the image edge, then its largest connected piece with holes filled.
    `seed` fixes OpenCV's random initialisation of the colour models, so a mask is repeatable."""
    height, width = rgb.shape[:2]
    scale = min(1.0, WORK_SIDE / max(height, width))
    small = cv2.resize(np.ascontiguousarray(rgb), (max(1, round(width * scale)),
                                                    max(1, round(height * scale))),
                       interpolation=cv2.INTER_AREA) if scale < 1 else np.ascontiguousarray(rgb)
    rows, columns = small.shape[:2]
    margin = max(1, round(BORDER * min(rows, columns)))
    if min(rows, columns) <= 2 * margin + 1:
        raise ValueError(f"the image is {width}x{height}: too small for an automatic mask")
    labels = np.zeros((rows, columns), np.uint8)
    models = (np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64))
    cv2.setRNGSeed(seed)
    cv2.grabCut(cv2.cvtColor(small, cv2.COLOR_RGB2BGR), labels,
                (margin, margin, columns - 2 * margin, rows - 2 * margin), *models, ITERATIONS,
                cv2.GC_INIT_WITH_RECT)
    found = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    pieces, count = ndimage.label(found)
    if count > 1:
        found = pieces == 1 + np.argmax(np.bincount(pieces.ravel())[1:])
    found = ndimage.binary_fill_holes(found)
    if scale < 1:
        found = cv2.resize(found.astype(np.uint8) * 255, (width, height),
                           interpolation=cv2.INTER_LINEAR) > 127
    return found
