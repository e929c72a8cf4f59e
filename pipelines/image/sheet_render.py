"""Drawing a deformed reconstruction as `popout deform-image` does: the input's own pixels on
the front sheet, and the reconstruction's hidden surface behind them.

Two meshes share the z-buffer. The front sheet (`front_sheet`) carries the input's colours and
alpha, so identity targets give the input back. The hidden surface is the reconstruction's
mesh less every triangle the rest pose shows (those are the front sheet's), coloured by the
reconstruction (`Reconstruction.surface_colours`): it shows where the motion uncovers what the
input did not see. Where both cover a pixel, the nearer wins, the sheet by a pixel's margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from datagen.geometry.cameras import Camera, project
from pipelines.image.front_sheet import FrontSheet
from pipelines.image.raster import Fragments, rasterize
from pipelines.image.render import ObjectRender

# The sheet wins a pixel against the hidden surface unless that is nearer by this many pixel
# widths (they meet along the silhouette).
SHEET_MARGIN_PIXELS = 3.0
# Hidden triangles whose centre is within this many pixels of the object's mask are kept.
MASK_SLACK = 2


@dataclass(frozen=True)
class HiddenSurface:
    """The rest-pose triangles the input does not show: vertices (n, 3), faces (m, 3) and a
    colour (n, 3) per vertex."""

    vertices: np.ndarray
    faces: np.ndarray
    colours: np.ndarray


def hidden_surface(vertices: np.ndarray, faces: np.ndarray, camera: Camera,
                   colours: np.ndarray, mask: np.ndarray) -> HiddenSurface:
    """The mesh less the triangles that are front-most at some pixel in the rest pose, and
    less those whose centre falls more than MASK_SLACK pixels off the object's `mask` (H, W):
    where the reconstruction reaches past the silhouette the input contradicts it (the slack
    keeps the sides of the true silhouette, whose centres lie just outside it)."""
    seen = np.unique(rasterize(vertices, faces, camera).face)
    keep = np.ones(len(faces), dtype=bool)
    keep[seen[seen >= 0]] = False
    uv, _ = project(vertices[faces].mean(axis=1), camera)
    column, row = np.floor(uv[:, 0] + 0.5).astype(int), np.floor(uv[:, 1] + 0.5).astype(int)
    inside = (column >= 0) & (column < mask.shape[1]) & (row >= 0) & (row < mask.shape[0])
    near = ndimage.binary_dilation(mask, iterations=MASK_SLACK)
    on = np.zeros(len(faces), dtype=bool)
    on[inside] = near[row[inside], column[inside]]
    return HiddenSurface(vertices, faces[keep & on], colours)


def _interpolate(fragments: Fragments, faces: np.ndarray, values: np.ndarray,
                 covered: np.ndarray) -> np.ndarray:
    """Per covered pixel (flat indices), the barycentric blend of per-vertex `values`."""
    corners = faces[fragments.face.ravel()[covered]]
    weights = fragments.barycentric.reshape(-1, 3)[covered]
    return np.einsum("nc,nc...->n...", weights, values[corners])


def _pixel_width(camera: Camera, depth: np.ndarray) -> np.ndarray:
    scale = 1.0 / camera.K[0, 0]
    return scale * depth if camera.projection == "perspective" else np.full_like(depth, scale)


def _lonely_pixels(sheet: FrontSheet, moved: np.ndarray, camera: Camera, depth: np.ndarray,
                   shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixel indices and vertex indices of the sheet's lonely vertices (no triangle)
    drawn as single pixels where they are front-most."""
    lonely = np.flatnonzero(sheet.lonely)
    if not len(lonely):
        return np.zeros(0, dtype=np.int64), lonely
    uv, z = project(moved[lonely], camera)
    column, row = np.floor(uv[:, 0] + 0.5).astype(int), np.floor(uv[:, 1] + 0.5).astype(int)
    inside = (column >= 0) & (column < shape[1]) & (row >= 0) & (row < shape[0])
    flat = row[inside] * shape[1] + column[inside]
    front = z[inside] < depth[flat]
    return flat[front], lonely[inside][front]


def render_sheet(sheet: FrontSheet, moved_sheet: np.ndarray, hidden: HiddenSurface,
                 moved_hidden: np.ndarray, camera: Camera) -> ObjectRender:
    """Draw the sheet with vertices `moved_sheet` and the hidden surface with `moved_hidden`
    (both in the rest order of their vertices) with `camera`."""
    shape = (camera.height, camera.width)
    n = shape[0] * shape[1]
    rgb, alpha = np.zeros((n, 3)), np.zeros(n)
    front = rasterize(moved_sheet, sheet.faces, camera)
    depth = front.depth.ravel().copy()
    covered = np.flatnonzero(front.mask)
    rgb[covered] = _interpolate(front, sheet.faces, sheet.colours, covered)
    alpha[covered] = _interpolate(front, sheet.faces, sheet.alpha, covered)
    pixels, vertices = _lonely_pixels(sheet, moved_sheet, camera, depth, shape)
    rgb[pixels], alpha[pixels] = sheet.colours[vertices], sheet.alpha[vertices]
    depth[pixels] = project(moved_sheet[vertices], camera)[1]
    on_sheet = np.isfinite(depth)
    shown_hidden = np.zeros(n, dtype=bool)
    if len(hidden.faces):
        back = rasterize(moved_hidden, hidden.faces, camera)
        behind = back.depth.ravel()
        margin = SHEET_MARGIN_PIXELS * _pixel_width(camera, np.where(on_sheet, depth, 1.0))
        shown_hidden = back.mask.ravel() & (~on_sheet | (behind < depth - margin))
        wins = np.flatnonzero(shown_hidden)
        rgb[wins] = _interpolate(back, hidden.faces, hidden.colours, wins)
        alpha[wins] = 1.0
    mask = on_sheet | shown_hidden
    return ObjectRender(np.clip(rgb, 0.0, 1.0).reshape(*shape, 3), alpha.reshape(shape),
                        mask.reshape(shape), shown_hidden.reshape(shape))
