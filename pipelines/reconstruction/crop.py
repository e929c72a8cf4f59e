"""Cropping an image to its object and the normalized frame the reconstructor works in.

Training views and user images go through the same steps: a square box around the mask's
bounding box (`crop_box`), the box cut out and resized to the network's input size
(`crop_image`), and the camera's intrinsics adjusted to the crop (`crop_camera`). Query points
then enter the network in normalized device coordinates of the crop (`to_ndc`): x and y in
[-1, 1] across the crop (grid_sample's convention with align_corners=False), and z the depth
relative to the plane `z_ref` in the same units, so the frame is isotropic and its scale is set
by the mask, not by the camera. `z_ref` is the camera's `distance` (its distance from the
object's centre), which is what the network learns to place the object around.

A user image has no camera: `framing_camera` gives the orthographic camera whose crop frame is
the reconstruction's world frame turned z-up (x right, y away from the viewer, z up, as the
characters are built), in crop units (the box spans 2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from datagen.geometry.cameras import ORTHOGRAPHIC_DISTANCE, Camera, look_at, to_camera, unproject

# Share of the mask's longer side added around it, split evenly between the two sides.
DEFAULT_MARGIN = 0.2
MASK_THRESHOLD = 127


@dataclass(frozen=True)
class CropBox:
    """A square of `side` pixels whose top-left pixel is (column x0, row y0); it may reach past
    the image, where the crop is padded with zeros."""

    x0: int
    y0: int
    side: int


def object_mask(coverage: np.ndarray) -> np.ndarray:
    """Boolean mask of an 8-bit coverage or alpha image (or a boolean one)."""
    coverage = np.asarray(coverage)
    if coverage.dtype == bool:
        return coverage
    return coverage > MASK_THRESHOLD


def crop_box(mask: np.ndarray, margin: float = DEFAULT_MARGIN) -> CropBox:
    """The square box centred on the mask's bounding box, its side the longer bounding-box side
    grown by `margin`; ValueError for an empty mask."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        raise ValueError("the object's mask is empty: no pixel is covered")
    extent = max(np.ptp(rows), np.ptp(cols)) + 1
    side = int(np.ceil(extent * (1.0 + margin)))
    centre_x = (cols.min() + cols.max() + 1) / 2.0
    centre_y = (rows.min() + rows.max() + 1) / 2.0
    return CropBox(int(np.floor(centre_x - side / 2.0)), int(np.floor(centre_y - side / 2.0)),
                   max(side, 1))


def jitter_box(box: CropBox, amount: float, rng: np.random.Generator) -> CropBox:
    """The box scaled by a factor in [1 - amount, 1 + amount] about its centre and shifted by up
    to `amount` of its side along each axis (a training augmentation: the points follow the box
    through `crop_camera`, so the labels stay exact)."""
    scale, shift_x, shift_y = rng.uniform(-amount, amount, 3)
    side = max(1, int(round(box.side * (1.0 + scale))))
    centre_x = box.x0 + box.side / 2.0 + shift_x * box.side
    centre_y = box.y0 + box.side / 2.0 + shift_y * box.side
    return CropBox(int(np.floor(centre_x - side / 2.0)), int(np.floor(centre_y - side / 2.0)),
                   side)


def crop_image(image: np.ndarray, box: CropBox, size: int) -> np.ndarray:
    """The box cut out of an (H, W) or (H, W, C) image, zero-padded, resized to size x size
    (area averaging when shrinking, bilinear when growing)."""
    height, width = image.shape[:2]
    pad = [(max(0, -box.y0), max(0, box.y0 + box.side - height)),
           (max(0, -box.x0), max(0, box.x0 + box.side - width))]
    padded = np.pad(image, pad + [(0, 0)] * (image.ndim - 2))
    y0, x0 = box.y0 + pad[0][0], box.x0 + pad[1][0]
    window = np.ascontiguousarray(padded[y0:y0 + box.side, x0:x0 + box.side])
    interpolation = cv2.INTER_AREA if box.side > size else cv2.INTER_LINEAR
    return cv2.resize(window, (size, size), interpolation=interpolation)


def crop_intrinsics(K: np.ndarray, box: CropBox, size: int) -> np.ndarray:
    """K of the cropped, resized image: pixel (u, v) of the input lands at
    ((u - x0 + 1/2) s - 1/2, (v - y0 + 1/2) s - 1/2) with s = size / side, for both camera
    models (an affine map of pixel coordinates)."""
    scale = size / box.side
    affine = np.array([[scale, 0.0, (0.5 - box.x0) * scale - 0.5],
                       [0.0, scale, (0.5 - box.y0) * scale - 0.5],
                       [0.0, 0.0, 1.0]])
    return affine @ np.asarray(K, dtype=np.float64)


def crop_camera(camera: Camera, box: CropBox, size: int) -> Camera:
    """The camera of the cropped, resized image."""
    return dataclasses.replace(camera, K=crop_intrinsics(camera.K, box, size), width=size,
                               height=size)


def _metres_to_ndc(cropped: Camera, z_ref: float) -> float:
    """NDC units per metre at depth z_ref (everywhere, for an orthographic camera)."""
    pixels = cropped.K[0, 0] if cropped.projection == "orthographic" else cropped.K[0, 0] / z_ref
    return 2.0 * pixels / cropped.width


def to_ndc(points: np.ndarray, cropped: Camera, z_ref: float) -> np.ndarray:
    """World points (n, 3) in the crop's normalized frame (see the module docstring)."""
    local = to_camera(np.asarray(points, dtype=np.float64), cropped)
    planar = local[:, :2] / local[:, 2:3] if cropped.projection == "perspective" else local[:, :2]
    pixels = planar @ cropped.K[:2, :2].T + cropped.K[:2, 2]
    xy = (pixels + 0.5) * (2.0 / cropped.width) - 1.0
    z = (local[:, 2] - z_ref) * _metres_to_ndc(cropped, z_ref)
    return np.column_stack([xy, z])


def from_ndc(ndc: np.ndarray, cropped: Camera, z_ref: float) -> np.ndarray:
    """Inverse of `to_ndc`: world points (n, 3) of normalized-frame points."""
    ndc = np.asarray(ndc, dtype=np.float64)
    pixels = (ndc[:, :2] + 1.0) * (cropped.width / 2.0) - 0.5
    depth = z_ref + ndc[:, 2] / _metres_to_ndc(cropped, z_ref)
    local = unproject(pixels, depth, cropped)
    return (local - cropped.world_to_camera[:3, 3]) @ cropped.rotation


def framing_camera(height: int, width: int, box: CropBox) -> Camera:
    """The orthographic camera of an (H, W) image whose crop frame for `box` is the world frame
    turned z-up: world (x, y, z) = crop-frame (x, z, -y), one unit = half the box side."""
    half = box.side / 2.0
    K = np.array([[half, 0.0, box.x0 + half - 0.5],
                  [0.0, half, box.y0 + half - 0.5],
                  [0.0, 0.0, 1.0]])
    distance = ORTHOGRAPHIC_DISTANCE
    eye = np.array([0.0, -distance, 0.0])
    return Camera(projection="orthographic", width=width, height=height, K=K,
                  world_to_camera=look_at(eye, np.zeros(3), np.array([0.0, 0.0, 1.0])),
                  near=distance - 2.0, far=distance + 2.0, azimuth_deg=-90.0,
                  elevation_deg=0.0, distance=distance, fill=1.0, target=np.zeros(3),
                  half_height=height / (2.0 * half))
