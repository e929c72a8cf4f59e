"""A z-buffered triangle rasterizer that says which surface point each pixel sees.

Image deformation needs, per pixel, the triangle and barycentric coordinates of the front-most
surface point (to find that point in the rest pose and fetch its colour), and a depth map (to
lift handle pixels and test visibility). The OpenGL back end of `datagen render` shades but
returns no triangle ids, so this samples every pixel centre directly: each triangle's candidate
pixels are those of its bounding box, barycentric coordinates decide coverage, and the nearest
candidate wins (the lower triangle index on a tie). Attributes are interpolated
perspective-correctly under a perspective camera. The loop over triangles is compiled by
numba: `popout edit` draws a pose per drag, at tens of thousands of triangles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from datagen.geometry.cameras import Camera, project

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
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    best = np.full(height * width, np.inf)
    face = np.full(height * width, -1, dtype=np.int64)
    bary = np.zeros((height * width, 3))
    _draw(np.ascontiguousarray(uv), np.ascontiguousarray(z), faces, width, height,
          camera.projection == "perspective", best, face, bary)
    return Fragments(face.reshape(height, width), bary.reshape(height, width, 3),
                     best.reshape(height, width))


@numba.njit(cache=True, nogil=True)
def _draw(uv: np.ndarray, z: np.ndarray, faces: np.ndarray, width: int, height: int,
          perspective: bool, best: np.ndarray, face: np.ndarray, bary: np.ndarray) -> None:
    """Write each covered pixel's nearest triangle, barycentric coordinates and depth into
    the flat buffers, triangle by triangle (triangles behind the camera are skipped)."""
    for tri in range(faces.shape[0]):
        a, b, c = faces[tri, 0], faces[tri, 1], faces[tri, 2]
        if z[a] <= 0 or z[b] <= 0 or z[c] <= 0:
            continue
        ax, ay, bx, by, cx, cy = uv[a, 0], uv[a, 1], uv[b, 0], uv[b, 1], uv[c, 0], uv[c, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0:
            continue
        x0 = max(np.ceil(min(ax, bx, cx) - _SNAP), 0.0)
        x1 = min(np.floor(max(ax, bx, cx) + _SNAP), width - 1.0)
        y0 = max(np.ceil(min(ay, by, cy) - _SNAP), 0.0)
        y1 = min(np.floor(max(ay, by, cy) + _SNAP), height - 1.0)
        for py in range(int(y0), int(y1) + 1):
            for px in range(int(x0), int(x1) + 1):
                wa = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
                wb = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
                wc = ((ax - px) * (by - py) - (ay - py) * (bx - px)) / area
                if wa < _EDGE or wb < _EDGE or wc < _EDGE:
                    continue
                if perspective:
                    ia, ib, ic = wa / z[a], wb / z[b], wc / z[c]
                    depth = 1.0 / (ia + ib + ic)
                    wa, wb, wc = ia * depth, ib * depth, ic * depth
                else:
                    depth = wa * z[a] + wb * z[b] + wc * z[c]
                pixel = py * width + px
                if depth < best[pixel]:
                    best[pixel] = depth
                    face[pixel] = tri
                    bary[pixel, 0], bary[pixel, 1], bary[pixel, 2] = wa, wb, wc
