"""The no-learning floor of reconstruction: the silhouette inflated by its distance transform.

Each mask pixel becomes a column of the object whose half-thickness is its distance to the
silhouette (in the crop's normalized units), centred on the depth of the object's centre. A
learned reconstructor that does not beat it has learned nothing beyond the mask. It returns
the same peeled layers as the layered model (two: entry and exit), so the surface, the points
and the image deformation treat both alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from pipelines.reconstruction.config import LayeredModelConfig
from pipelines.reconstruction.crop import CropBox, crop_image
from pipelines.reconstruction.layered_surface import PredictedLayers

# The floor's albedo where it has no better guess: mid-grey (it takes the input's colours on
# the front through the front sheet).
GREY = 0.5


@dataclass(frozen=True)
class InflatedSilhouette:
    """The floor, cropping and gridding as a layered model of `config` would."""

    config: LayeredModelConfig = field(default_factory=lambda: LayeredModelConfig(layers=2))

    def layers(self, pixels: np.ndarray, coverage: np.ndarray, box: CropBox) -> PredictedLayers:
        """The inflated silhouette of the image's coverage (the network input is not read)."""
        size = self.config.output_size
        on_mask = crop_image(coverage.astype(np.float32), box, size) > 0.5
        half = ndimage.distance_transform_edt(on_mask) * (2.0 / size)
        depth = np.stack([-half, half])
        exists = np.stack([on_mask, on_mask])
        return PredictedLayers(depth, exists, np.full((2, size, size, 3), GREY))
