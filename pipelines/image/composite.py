"""The background the object leaves, filled by inpainting, and the deformed object over it."""

from __future__ import annotations

import cv2
import numpy as np

from pipelines.image.render import ObjectRender

# Inpainted region: the object's mask grown by this many pixels, so its anti-aliased edge goes.
GROW_PIXELS = 2
# Neighbourhood radius of OpenCV's Telea inpainting, in pixels.
INPAINT_RADIUS = 5


def inpaint_background(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The input (H, W, 3 uint8) with the object's region filled from its surroundings."""
    kernel = np.ones((2 * GROW_PIXELS + 1, 2 * GROW_PIXELS + 1), np.uint8)
    region = cv2.dilate(mask.astype(np.uint8), kernel)
    return cv2.inpaint(np.ascontiguousarray(rgb), region, INPAINT_RADIUS, cv2.INPAINT_TELEA)


def composite(background: np.ndarray, render: ObjectRender, blend: bool = True) -> np.ndarray:
    """The deformed object (H, W, 3 uint8) over the inpainted background: blended by its
    alpha, or (`blend` False, for an RGBA output that keeps the alpha apart) its colour alone
    where it covers a pixel."""
    out = background.astype(np.float64) / 255.0
    mask = render.mask
    alpha = render.alpha[mask][:, None] if blend else 1.0
    out[mask] = alpha * render.rgb[mask] + (1.0 - alpha) * out[mask]
    return np.round(out * 255.0).astype(np.uint8)
