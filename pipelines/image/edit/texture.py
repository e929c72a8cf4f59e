"""Colours of hidden surfaces from the reconstructor's texture branch, with the image encoded
once per session: `texture` encodes the image on every call, which a drag cannot afford."""

from __future__ import annotations

import numpy as np
import torch

from datagen.geometry.cameras import Camera
from pipelines.image.render import HiddenColours
from pipelines.reconstruction.crop import crop_camera, to_ndc
from pipelines.reconstruction.model import ReconModel
from pipelines.reconstruction.reconstruct import CHUNK, encode_image


def texture_sampler(model: ReconModel, image: np.ndarray, camera: Camera,
                    mask: np.ndarray | None) -> HiddenColours:
    """RGB in [0, 1] at world points, as `reconstruct.texture(model, image, camera, points,
    mask=mask)` computes them (the same features and chunks), from one encoding."""
    features, box, _ = encode_image(model, image, mask)
    cropped = crop_camera(camera, box, model.config.image_size)
    device = next(model.parameters()).device

    def colours(points: np.ndarray) -> np.ndarray:
        ndc = to_ndc(np.asarray(points, dtype=np.float64), cropped, camera.distance)
        out = []
        with torch.no_grad():
            for start in range(0, len(ndc), CHUNK):
                part = torch.from_numpy(ndc[start:start + CHUNK].astype(np.float32))[None]
                out.append(model.colours(features, part.to(device))[0])
        return np.clip(torch.cat(out).cpu().numpy().astype(np.float64), 0.0, 1.0)

    return colours
