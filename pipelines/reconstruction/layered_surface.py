"""The surface of an image's object from predicted peeled depth layers.

A point is inside where it lies between an entry layer and its exit at its pixel. The entry
of the first pair exists on every pixel of the input mask (resampled to the layer grid), so
seen from the input camera the reconstruction is the mask; the later pairs exist where their
entry's hit probability passes 1/2. The field marching cubes reads is, per pixel column, the
larger over pairs of min(z - entry, exit - z) (positive inside), clipped to one voxel so that
a silhouette crossing falls half-way between an inside and an outside pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
import trimesh
from skimage.measure import marching_cubes

from datagen.geometry.cameras import Camera
from pipelines.reconstruction.config import LayeredModelConfig
from pipelines.reconstruction.crop import CropBox, crop_image, from_ndc
from pipelines.reconstruction.layered_model import LayeredModel

# Depth range of the normalized frame searched for the surface (the object's bounding sphere
# lies within about +-1 of its centre's depth, which is where z = 0 is).
DEPTH_RANGE = 1.3
HIT = 0.5


@dataclass(frozen=True)
class PredictedLayers:
    """Layers of one image on the output grid: depth (K, S, S) in the normalized frame, which
    layers exist (K, S, S) bool (entries and their exits together), albedo (K, S, S, 3)."""

    depth: np.ndarray
    exists: np.ndarray
    albedo: np.ndarray


class LayerSource(Protocol):
    """A reconstructor that gives layers without a network (the inflated-silhouette floor, the
    true layers of a render): it crops and grids as a layered model of its `config` would."""

    config: LayeredModelConfig

    def layers(self, pixels: np.ndarray, coverage: np.ndarray, box: CropBox) -> PredictedLayers:
        """Layers of the image whose network input is `pixels` and coverage `coverage`,
        cropped to `box`."""


def predict_layers(model: LayeredModel, pixels: np.ndarray, coverage: np.ndarray,
                   box: CropBox) -> PredictedLayers:
    """Run the model on one network input (4, S_in, S_in) and decide which layers exist: the
    first pair on the mask (`coverage` of the full image, cropped to `box`), later pairs where
    their entry's hit probability passes 1/2 within it."""
    device = next(model.parameters()).device
    with torch.no_grad():
        out = model(torch.from_numpy(pixels)[None].to(device))
    depth = out.depth[0].cpu().numpy().astype(np.float64)
    hit = torch.sigmoid(out.hit_logits[0]).cpu().numpy()
    albedo = out.albedo[0].permute(0, 2, 3, 1).cpu().numpy()
    size = depth.shape[-1]
    on_mask = crop_image(coverage.astype(np.float32), box, size) > 0.5
    exists = np.zeros(depth.shape, dtype=bool)
    exists[0] = exists[1] = on_mask
    for entry in range(2, depth.shape[0], 2):
        exists[entry] = exists[entry + 1] = on_mask & (hit[entry] > HIT)
    return PredictedLayers(depth, exists, albedo)


def inside_field(layers: PredictedLayers, z: np.ndarray) -> np.ndarray:
    """The signed field (S, S, Z) indexed [column, row, depth] at depths `z` (see the module
    docstring), clipped to one voxel."""
    size = layers.depth.shape[-1]
    voxel = 2.0 / size
    field = np.full((size, size, len(z)), -voxel)
    for entry in range(0, layers.depth.shape[0], 2):
        start = layers.depth[entry].T[..., None]
        end = layers.depth[entry + 1].T[..., None]
        inside = np.minimum(z - start, end - z)
        field = np.where(layers.exists[entry].T[..., None], np.maximum(field, inside), field)
    return np.clip(field, -voxel, voxel)


def layered_surface(layers: PredictedLayers, cropped: Camera, z_ref: float) -> trimesh.Trimesh:
    """The marching-cubes surface of the layers' inside (world frame of the camera whose crop
    camera is `cropped`, depth origin `z_ref`); ValueError when nothing is inside."""
    size = layers.depth.shape[-1]
    voxel = 2.0 / size
    steps = int(np.ceil(DEPTH_RANGE / voxel))
    z = np.arange(-steps, steps + 1) * voxel
    field = inside_field(layers, z)
    if field.max() <= 0:
        raise ValueError("the predicted layers enclose no volume (an empty mask or an "
                         "untrained checkpoint?)")
    vertices, faces, _, _ = marching_cubes(np.pad(field, 1, constant_values=-voxel), 0.0)
    ndc = np.column_stack([(vertices[:, 0] - 1 + 0.5) * voxel - 1.0,
                           (vertices[:, 1] - 1 + 0.5) * voxel - 1.0,
                           (vertices[:, 2] - 1 - steps) * voxel])
    mesh = trimesh.Trimesh(from_ndc(ndc, cropped, z_ref), faces)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def layer_point_colours(layers: PredictedLayers, cropped: Camera,
                        z_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """World points (n, 3) of every existing layer pixel and their albedo (n, 3) in [0, 1]."""
    size = layers.depth.shape[-1]
    voxel = 2.0 / size
    k, rows, columns = np.nonzero(layers.exists)
    ndc = np.column_stack([(columns + 0.5) * voxel - 1.0, (rows + 0.5) * voxel - 1.0,
                           layers.depth[k, rows, columns]])
    return from_ndc(ndc, cropped, z_ref), layers.albedo[k, rows, columns]
