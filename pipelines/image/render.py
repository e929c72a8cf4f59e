"""A deformed mesh drawn with the input's camera, coloured from the input where the rest pose
showed it and from a colour function where it was hidden (the image benchmark draws the
ground-truth mesh so; reconstructions are drawn by `sheet_render`).

Every pixel the deformed mesh covers sees one surface point (triangle and barycentric
coordinates); the same coordinates in the rest-pose mesh give where that point was. If the
rest pose showed it (its projection falls on the object's mask and is the front-most surface
there), its colour is the input's at that projection; otherwise it is asked of the texture.
With identity targets every covered pixel thus reads its own input colour.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from datagen.geometry.cameras import Camera, project
from pipelines.image.raster import Fragments, rasterize

# RGB in [0, 1] of world points [n, 3] in the rest pose, for the parts the input hides.
HiddenColours = Callable[[np.ndarray], np.ndarray]
# A rest-pose point counts as shown when its depth is within this many pixel widths of the
# front-most surface at its pixel (steep surfaces change depth fast within a pixel).
VISIBLE_PIXELS = 3.0
# Points whose weights a mesh vertex interpolates (inverse-distance weighting).
CARRY_NEIGHBOURS = 4


@dataclass(frozen=True)
class ObjectRender:
    """The deformed object alone: RGB (H, W, 3) float in [0, 1] on its mask, its coverage
    alpha (H, W) in [0, 1], its mask, and which of its pixels were coloured as hidden in the
    input."""

    rgb: np.ndarray
    alpha: np.ndarray
    mask: np.ndarray
    hidden: np.ndarray


def carry_weights(points: np.ndarray, weights: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Weights [m, h] at query positions by inverse-distance weighting of the nearest points'
    weights (rows keep summing to one): the points' weights carried to the mesh vertices."""
    distance, nearest = cKDTree(points).query(queries, CARRY_NEIGHBOURS)
    inverse = 1.0 / np.maximum(distance, 1e-12)
    inverse /= inverse.sum(axis=1, keepdims=True)
    return np.einsum("mk,mkh->mh", inverse, weights[nearest])


def point_colours(points: np.ndarray, colors: np.ndarray) -> HiddenColours:
    """Hidden colours from the nearest of coloured points (a reconstruction's `colors`)."""
    tree = cKDTree(points)
    return lambda queries: colors[tree.query(queries)[1]]


def render_deformed(rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray, camera: Camera,
                    image: np.ndarray, mask: np.ndarray, rest_fragments: Fragments,
                    hidden_colours: HiddenColours) -> ObjectRender:
    """Draw the mesh with vertices `deformed` (rest positions `rest`, same faces) coloured from
    the input `image` (H, W, 3 uint8) and its object `mask`, or from `hidden_colours`."""
    fragments = rasterize(deformed, faces, camera)
    covered = np.flatnonzero(fragments.mask)
    corners = rest[faces[fragments.face.ravel()[covered]]]
    points = np.einsum("nc,ncd->nd", fragments.barycentric.reshape(-1, 3)[covered], corners)
    uv, depth = project(points, camera)
    shown = _shown(uv, depth, mask, rest_fragments, camera)
    colours = np.empty((len(covered), 3))
    colours[shown] = _sample(image, mask, uv[shown])
    if (~shown).any():
        colours[~shown] = np.clip(hidden_colours(points[~shown]), 0.0, 1.0)
    height, width = mask.shape
    rgb = np.zeros((height * width, 3))
    rgb[covered] = colours
    hidden = np.zeros(height * width, dtype=bool)
    hidden[covered[~shown]] = True
    return ObjectRender(rgb.reshape(height, width, 3), fragments.mask.astype(np.float64),
                        fragments.mask, hidden.reshape(height, width))


def _shown(uv: np.ndarray, depth: np.ndarray, mask: np.ndarray, rest_fragments: Fragments,
           camera: Camera) -> np.ndarray:
    """Whether each rest-pose point was visible in the input: on the mask and front-most."""
    height, width = mask.shape
    column, row = np.floor(uv[:, 0] + 0.5).astype(int), np.floor(uv[:, 1] + 0.5).astype(int)
    inside = (column >= 0) & (column < width) & (row >= 0) & (row < height)
    column, row = np.clip(column, 0, width - 1), np.clip(row, 0, height - 1)
    pixel = 1.0 / camera.K[0, 0] * (depth if camera.projection == "perspective" else 1.0)
    front = np.abs(rest_fragments.depth[row, column] - depth) <= VISIBLE_PIXELS * pixel
    return inside & mask[row, column] & front


def _sample(image: np.ndarray, mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear input colours [n, 3] in [0, 1] at pixel positions [n, 2], from the object's
    pixels only (mask-weighted), so the background does not bleed in at the silhouette."""
    weight = mask.astype(np.float64)
    layers = np.dstack([image.astype(np.float64) / 255.0 * weight[..., None], weight])
    at = np.stack([uv[:, 1], uv[:, 0]])
    sampled = np.stack([ndimage.map_coordinates(layers[..., c], at, order=1, mode="nearest")
                        for c in range(4)], axis=1)
    return sampled[:, :3] / np.maximum(sampled[:, 3:], 1e-6)
