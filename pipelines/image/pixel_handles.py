"""Handles and targets given as pixels, lifted to the reconstructed object.

Handles file: one handle per line, `u v` in pixels (column, row; pixel centres are integers).
Each is lifted to the front-most reconstructed surface point under that pixel (every mask pixel
has one: `Reconstruction.front_depth`) and then to the nearest reconstructed point (the points
carry the weights). Targets file: one line per handle,
in order, `u v` (the handle keeps its depth) or `u v dz`, dz in pixels at the handle's depth,
positive away from the camera. Blank lines and '#' comments are skipped, as in `popout deform`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.geometry.cameras import Camera, unproject
from pipelines.deform.handle_files import HandleFileError, numbered_lines, parse_floats
from pipelines.deform.handles import handle_vertices


@dataclass(frozen=True)
class PixelHandles:
    """Handle pixels [h, 2] (u, v) and the file line each came from, for errors."""

    path: Path
    pixels: np.ndarray
    lines: np.ndarray


def read_pixel_handles(path: Path, mask: np.ndarray) -> PixelHandles:
    """Handle pixels from a handles file; a pixel outside the image or the object's mask is a
    one-line error naming its line."""
    numbered = numbered_lines(path, "handles")
    tokens = [t for _, t in numbered]
    if any(len(t) != 2 for t in tokens):
        raise HandleFileError(f"handles file {path}: each line must be a pixel 'u v'")
    pixels = parse_floats(path, tokens, 2, "handles")
    lines = np.array([line for line, _ in numbered])
    for line, pixel in zip(lines, pixels, strict=True):
        if not _on(mask, pixel):
            raise HandleFileError(f"handles file {path} line {line}: pixel "
                                  f"({pixel[0]:g}, {pixel[1]:g}) is off the object")
    _, first, inverse = np.unique(pixels, axis=0, return_index=True, return_inverse=True)
    repeated = np.flatnonzero(first[inverse.ravel()] != np.arange(len(pixels)))
    if len(repeated):
        again = repeated[0]
        raise HandleFileError(f"handles file {path} lines {lines[first[inverse.ravel()][again]]} "
                              f"and {lines[again]} give the same pixel; give distinct handles")
    return PixelHandles(path, pixels, lines)


def read_pixel_targets(path: Path, count: int) -> np.ndarray:
    """Targets [h, 3] as (u, v, dz) from a targets file with one line per handle (dz 0 when a
    line gives only `u v`)."""
    numbered = numbered_lines(path, "targets")
    if len(numbered) != count:
        raise HandleFileError(f"targets file {path} has {len(numbered)} lines but there are "
                              f"{count} handles; give one line per handle")
    rows = []
    for line, tokens in numbered:
        if len(tokens) not in (2, 3):
            raise HandleFileError(f"targets file {path} line {line}: expected 'u v' or 'u v dz'")
        rows.append(np.r_[parse_floats(path, [tokens], len(tokens), "targets")[0], 0.0][:3])
    return np.array(rows)


def lift_handles(handles: PixelHandles, front_depth: np.ndarray, camera: Camera,
                 points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each handle's reconstructed point (indices [h]: the nearest, or the nearest one no
    earlier handle took, so that handles a few pixels apart stay distinct) and the depth [h] of
    the front-most surface point under its pixel (`front_depth`, finite on the mask)."""
    depths = np.array([front_depth[_pixel_index(pixel)] if _on(np.isfinite(front_depth), pixel)
                       else np.inf for pixel in handles.pixels])
    for line, pixel, depth in zip(handles.lines, handles.pixels, depths, strict=True):
        if not np.isfinite(depth):
            raise HandleFileError(f"handles file {handles.path} line {line}: pixel "
                                  f"({pixel[0]:g}, {pixel[1]:g}) is off the object")
    if len(handles.pixels) >= len(points):
        raise HandleFileError(f"handles file {handles.path} has {len(handles.pixels)} handles "
                              f"but the reconstruction only {len(points)} points")
    surface = _to_world(unproject(handles.pixels, depths, camera), camera)
    return handle_vertices(points, surface), depths


def handle_displacements(pixels: np.ndarray, targets: np.ndarray, depths: np.ndarray,
                         camera: Camera, fraction: float = 1.0) -> np.ndarray:
    """World displacements [h, 3] that carry each handle's surface point from its pixel and
    depth to its target (u, v, dz), `fraction` of the way (0: rest, 1: target).

    Measured between the two unprojected positions rather than from the lifted point, so
    identity targets give exactly zero and equal pixel offsets give equal translations."""
    metres_per_pixel = 1.0 / camera.K[0, 0]
    if camera.projection == "perspective":
        metres_per_pixel = depths / camera.K[0, 0]
    start = unproject(pixels, depths, camera)
    end = unproject(targets[:, :2], depths + targets[:, 2] * metres_per_pixel, camera)
    return fraction * (end - start) @ camera.rotation


def _to_world(points_camera: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera-frame points (n, 3) in the world frame."""
    return points_camera @ camera.rotation + camera.eye


def _pixel_index(pixel: np.ndarray) -> tuple[int, int]:
    """(row, column) of the pixel whose centre is nearest (u, v)."""
    return int(np.floor(pixel[1] + 0.5)), int(np.floor(pixel[0] + 0.5))


def _on(mask: np.ndarray, pixel: np.ndarray) -> bool:
    """Whether (u, v) falls on a True pixel of `mask`."""
    row, column = _pixel_index(pixel)
    return 0 <= row < mask.shape[0] and 0 <= column < mask.shape[1] and bool(mask[row, column])
