"""A z-buffered triangle rasterizer in NumPy that says which surface point each pixel sees.

Image deformation needs, per pixel, the triangle and barycentric coordinates of the front-most
surface point (to find that point in the rest pose and fetch its colour), and a depth map (to
lift handle pixels and test visibility). The OpenGL back end of `datagen render` shades but
returns no triangle ids, so this samples every pixel centre directly: each triangle's candidate
pixels are those of its bounding box, barycentric coordinates decide coverage, and the nearest
candidate wins. Attributes are interpolated perspective-correctly under a perspective camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry.cameras import Camera, project

# Candidate (triangle, pixel) pairs processed at once: about 160 bytes each at the peak.
_CHUNK = 500_000
# Coverage tolerance on barycentric coordinates, so pixels on a shared edge are not lost.
_EDGE = -1e-9
# Bounding boxes grow by this many pixels, so a vertex that lands on a pixel centre up to
# rounding (a pixel lifted to 3D and projected back) still covers that pixel.
_SNAP = 1e-6


@dataclass(frozen=True)
class Fragments:
    """What each pixel of an (H, W) image sees of a triangle mesh.

    face: int64, the triangle index, -1 where nothing is hit; barycentric: float64 (H, W, 3)
    coordinates in that triangle (perspective-correct, zero where nothing is hit); depth:
    float64 z-depth along the camera axis, inf where nothing is hit.
    """

    face: np.ndarray
    barycentric: np.ndarray
    depth: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: the pixels the mesh covers."""
        return self.face >= 0


def rasterize(vertices: np.ndarray, faces: np.ndarray, camera: Camera) -> Fragments:
    """Rasterize a triangle mesh (world coordinates) at the pixel centres of `camera`."""
    height, width = camera.height, camera.width
    uv, z = project(np.asarray(vertices, dtype=np.float64), camera)
    faces = np.asarray(faces, dtype=np.int64)
    corners = uv[faces]
    low = np.maximum(np.ceil(corners.min(axis=1) - _SNAP), 0).astype(np.int64)
    high = np.minimum(np.floor(corners.max(axis=1) + _SNAP),
                      [width - 1, height - 1]).astype(np.int64)
    span = np.maximum(high - low + 1, 0)
    count = span[:, 0] * span[:, 1]
    in_front = (z[faces] > 0).all(axis=1)
    keep = np.flatnonzero((count > 0) & in_front)
    best = np.full(height * width, np.inf)
    face = np.full(height * width, -1, dtype=np.int64)
    bary = np.zeros((height * width, 3))
    for chunk in _chunks(keep, count[keep]):
        pixel, depth, tri, coords = _candidates(chunk, corners, z[faces], low, span, width,
                                                camera.projection == "perspective")
        order = np.lexsort((depth, pixel))
        first = order[np.r_[True, pixel[order][1:] != pixel[order][:-1]]]
        pixel, depth = pixel[first], depth[first]
        closer = depth < best[pixel]
        target = pixel[closer]
        best[target] = depth[closer]
        face[target] = tri[first][closer]
        bary[target] = coords[first][closer]
    return Fragments(face.reshape(height, width), bary.reshape(height, width, 3),
                     best.reshape(height, width))


def _chunks(faces: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    """Split triangle indices into runs of at most about _CHUNK candidate pixels."""
    cuts = np.searchsorted(np.cumsum(counts), np.arange(_CHUNK, counts.sum(), _CHUNK))
    return [part for part in np.split(faces, np.unique(np.r_[cuts + 1])) if len(part)]


def _candidates(tris: np.ndarray, corners: np.ndarray, z: np.ndarray, low: np.ndarray,
                span: np.ndarray, width: int, perspective: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Covered (pixel index, depth, triangle, barycentric) of the triangles' bounding boxes."""
    counts = span[tris, 0] * span[tris, 1]
    tri = np.repeat(tris, counts)
    offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    px = low[tri, 0] + offset % span[tri, 0]
    py = low[tri, 1] + offset // span[tri, 0]
    a, b, c = (corners[tri, i] for i in range(3))
    area = _cross(b - a, c - a)
    point = np.stack([px, py], axis=1).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        coords = np.stack([_cross(b - point, c - point), _cross(c - point, a - point),
                           _cross(a - point, b - point)], axis=1) / area[:, None]
    inside = (area != 0) & (coords >= _EDGE).all(axis=1)
    tri, coords, px, py = tri[inside], coords[inside], px[inside], py[inside]
    depths = z[tri]
    if perspective:
        inverse = coords / depths
        depth = 1.0 / inverse.sum(axis=1)
        coords = inverse * depth[:, None]
    else:
        depth = (coords * depths).sum(axis=1)
    return py * width + px, depth, tri, coords


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z component of the cross product of 2D vectors (n, 2)."""
    return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
