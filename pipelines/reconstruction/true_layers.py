"""The ceiling of the layered representation: a render's own peeled layers, meshed as a
network's predicted layers are.

`recon-eval --oracle` scores it beside the network on the same views. What it loses against
the true mesh is what the representation loses (K layers on the output grid, marching cubes);
whatever a network scores beyond it is the network's error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipelines.reconstruction.config import LayeredModelConfig
from pipelines.reconstruction.crop import CropBox, crop_camera
from pipelines.reconstruction.data import camera_from_row
from pipelines.reconstruction.layer_targets import layer_targets
from pipelines.reconstruction.layered_surface import PredictedLayers


@dataclass(frozen=True)
class TrueLayers:
    """The stored layers of one render `view` (a row with the layer columns), cropped and
    gridded as a layered model of `config` would crop and grid its prediction."""

    view: dict[str, Any]
    config: LayeredModelConfig = field(default_factory=LayeredModelConfig)

    def layers(self, pixels: np.ndarray, coverage: np.ndarray, box: CropBox) -> PredictedLayers:
        """The view's layers on the output grid of the crop `box` (the image is not read)."""
        camera = camera_from_row(self.view)
        targets = layer_targets(self.view, camera,
                                crop_camera(camera, box, self.config.image_size),
                                self.config.output_size)
        entries = targets["hits"][0::2] > 0
        return PredictedLayers(targets["depth"].astype(np.float64),
                               np.repeat(entries, 2, axis=0),
                               targets["albedo"].transpose(0, 2, 3, 1))
