"""The input's visible surface as a mesh: one vertex per mask pixel, lifted to its depth.

Image deformation moves the input's own pixels: each mask pixel becomes a vertex at its
front-most surface point (`Reconstruction.front_depth`), carrying the pixel's colour and
alpha, and neighbouring pixels are joined into triangles unless the depth jumps between them
(an arm in front of the torso is a separate sheet). Drawn undeformed with the input camera,
every vertex lands on its own pixel centre, so identity targets give the input back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from datagen.geometry.cameras import Camera, unproject

# Neighbouring pixels whose depths differ by more than this many pixel widths are not joined.
TEAR_PIXELS = 4.0


@dataclass(frozen=True)
class FrontSheet:
    """Vertices (n, 3) in the world frame, triangles (m, 3), each vertex's pixel (n, 2) as
    (column, row), its colour (n, 3) in [0, 1] and alpha (n,) in [0, 1]; `lonely` marks the
    vertices no triangle uses (drawn as single pixels)."""

    vertices: np.ndarray
    faces: np.ndarray
    pixels: np.ndarray
    colours: np.ndarray
    alpha: np.ndarray
    lonely: np.ndarray


def _pixel_width(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """World size of a pixel at each depth."""
    scale = 1.0 / camera.K[0, 0]
    return scale * depth if camera.projection == "perspective" else np.full_like(depth, scale)


def extend_depth(depth: np.ndarray, where: np.ndarray) -> np.ndarray:
    """`depth` (finite on some pixels) on the pixels `where`: its own value, or the nearest
    finite pixel's; inf elsewhere."""
    known = np.isfinite(depth)
    if not known.any():
        raise ValueError("no pixel has a depth")
    _, (rows, columns) = ndimage.distance_transform_edt(~known, return_indices=True)
    return np.where(where, depth[rows, columns], np.inf)


def front_sheet(depth: np.ndarray, camera: Camera, rgb: np.ndarray,
                alpha: np.ndarray) -> FrontSheet:
    """The sheet of the pixels where `depth` (H, W) is finite, coloured by `rgb` (H, W, 3
    uint8) with coverage `alpha` (H, W) in [0, 1]."""
    height, width = depth.shape
    on = np.isfinite(depth)
    index = np.full(depth.shape, -1, dtype=np.int64)
    rows, columns = np.nonzero(on)
    index[rows, columns] = np.arange(len(rows))
    pixels = np.column_stack([columns, rows]).astype(np.float64)
    z = depth[rows, columns]
    local = unproject(pixels, z, camera)
    vertices = (local - camera.world_to_camera[:3, 3]) @ camera.rotation
    tear = TEAR_PIXELS * _pixel_width(camera, z)
    # The corners of every 2x2 block: a, b on top, c, d below. A full block is split along
    # b-c; a block missing one corner gets the triangle of the other three.
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    present = np.stack([a, b, c, d]) >= 0
    count = present.sum(axis=0)
    full = count == 4
    only_missing = [(count == 3) & ~present[i] for i in range(4)]
    triangles = [((a, c, b), full | only_missing[3]), ((b, c, d), full | only_missing[0]),
                 ((a, c, d), only_missing[1]), ((a, d, b), only_missing[2])]
    faces = np.concatenate([np.column_stack(corners)[chosen] for corners, chosen in triangles])
    spread = np.ptp(z[faces], axis=1)
    faces = faces[spread <= tear[faces].min(axis=1)]
    used = np.zeros(len(rows), dtype=bool)
    used[faces.ravel()] = True
    colours = rgb[rows, columns].astype(np.float64) / 255.0
    return FrontSheet(vertices, faces, pixels, colours, alpha[rows, columns].astype(np.float64),
                      ~used)
