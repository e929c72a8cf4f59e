"""A render view's peeled depth layers as training targets in the crop's normalized frame.

The view is cropped as every image is (`pipelines.reconstruction.data.view_input`); each pixel
centre of the output grid (the crop resized to `output_size`) takes the stored layers of the
nearest layer-grid pixel (nearest, not bilinear: averaging depths across a silhouette would
invent surfaces). Depths go to the normalized frame's z (`crop.to_ndc`: relative to the
camera's `distance`, in units of half the crop side), the same convention inference reads back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torch import Tensor

from datagen.geometry.cameras import Camera
from pipelines.reconstruction.crop import CropBox, crop_camera
from pipelines.reconstruction.data import VIEW_COLUMNS, TensorFields, view_input
from pipelines.reconstruction.images import decode_png

LAYER_COLUMNS = ["layer_count", "layer_size", "layer_K", "layer_depth", "layer_albedo_png"]


def output_pixels(cropped: Camera, camera: Camera, output_size: int) -> np.ndarray:
    """Pixel coordinates (S*S, 2) in `camera`'s image of the output grid's pixel centres
    (row-major) of the crop seen by `cropped` (the crop camera at the network input size)."""
    out = crop_camera(cropped, CropBox(0, 0, cropped.width), output_size)
    cells = np.arange(output_size, dtype=np.float64)
    columns, rows = np.meshgrid(cells, cells)
    grid = np.column_stack([columns.ravel(), rows.ravel()])
    # Both cameras share rotation and translation: their pixels differ by an affine map.
    affine = camera.K @ np.linalg.inv(out.K)
    return grid @ affine[:2, :2].T + affine[:2, 2]


def metres_to_ndc(cropped: Camera, z_ref: float) -> float:
    """Normalized-frame units per metre of depth (see `crop.to_ndc`)."""
    pixels = cropped.K[0, 0] if cropped.projection == "orthographic" else cropped.K[0, 0] / z_ref
    return 2.0 * pixels / cropped.width


def layer_targets(row: dict[str, Any], camera: Camera, cropped: Camera,
                  output_size: int) -> dict[str, np.ndarray]:
    """Depth (K, S, S) float32 in the normalized frame, hits (K, S, S) float32 in {0, 1} and
    albedo (K, 3, S, S) float32 in [0, 1] of a render row on its crop's output grid."""
    count, size = int(row["layer_count"]), int(row["layer_size"])
    depth = np.asarray(row["layer_depth"], dtype=np.float32).reshape(count, size, size)
    albedo = decode_png(row["layer_albedo_png"]).reshape(size, count, size, 3)
    layer_K = np.asarray(row["layer_K"], dtype=np.float64).reshape(3, 3)
    pixels = output_pixels(cropped, camera, output_size)
    to_layer = layer_K @ np.linalg.inv(camera.K)
    at = pixels @ to_layer[:2, :2].T + to_layer[:2, 2]
    column, line = np.floor(at[:, 0] + 0.5).astype(int), np.floor(at[:, 1] + 0.5).astype(int)
    inside = (column >= 0) & (column < size) & (line >= 0) & (line < size)
    column, line = np.clip(column, 0, size - 1), np.clip(line, 0, size - 1)
    sampled = depth[:, line, column] * inside
    hits = sampled > 0
    z = np.where(hits, (sampled - camera.distance) * metres_to_ndc(cropped, camera.distance),
                 0.0)
    colours = albedo[line, :, column].transpose(1, 2, 0).astype(np.float32) / 255.0
    colours *= hits[:, None, :]
    shape = (count, output_size, output_size)
    return {"depth": z.reshape(shape).astype(np.float32),
            "hits": hits.reshape(shape).astype(np.float32),
            "albedo": colours.reshape(count, 3, output_size, output_size)}


@dataclass
class LayerBatch(TensorFields):
    """Views (B) with their inputs (B, 4, S_in, S_in) and layer targets on the output grid:
    depth and hits (B, K, S, S), albedo (B, K, 3, S, S) (see `layer_targets`)."""

    sample_ids: list[str]
    images: Tensor
    depth: Tensor
    hits: Tensor
    albedo: Tensor


@dataclass(frozen=True)
class LayerExamples:
    """The layered reconstructor's examples: a view's input and its layer targets, the crop
    jittered by `crop_jitter` (0: the exact crop of inference)."""

    size: int
    margin: float
    output_size: int
    crop_jitter: float = 0.0
    view_columns: list[str] = field(default_factory=lambda: [*VIEW_COLUMNS, *LAYER_COLUMNS])
    needs_samples: bool = False

    def __call__(self, view: dict[str, Any], samples: dict[str, Any] | None,
                 rng: np.random.Generator) -> dict[str, np.ndarray]:
        if "layer_depth" not in view:
            raise ValueError(f"render view {view['sample_id']} has no depth layers")
        image, camera, cropped = view_input(view, self.size, self.margin, self.crop_jitter, rng)
        return {"image": image, **layer_targets(view, camera, cropped, self.output_size)}

    def batch(self, sample_ids: list[str], arrays: dict[str, Tensor]) -> LayerBatch:
        return LayerBatch(sample_ids, arrays["image"], arrays["depth"], arrays["hits"],
                          arrays["albedo"])
