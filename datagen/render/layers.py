"""Peeled depth-layer targets of a rendered view: per pixel, the first K surface crossings
along its ray (entry, exit, entry, exit, ...) with their depth, albedo and normal.

They are the layered reconstructor's training targets. The layer grid is the view's camera
resized to `size` x `size` (`datagen.geometry.cameras.resized_camera`), so the same camera
model projects into the image and into the layers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry.cameras import Camera, resized_camera
from datagen.geometry.raycast import peel
from datagen.render.backends.base import RenderMesh


@dataclass(frozen=True)
class LayerSettings:
    """How many crossings per pixel are kept, and the layer grid's side in pixels."""

    count: int = 4
    size: int = 256

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError("keep at least one depth layer")
        if not 8 <= self.size <= 4096:
            raise ValueError("the layer grid's side must lie in [8, 4096]")


@dataclass(frozen=True, eq=False)
class ViewLayers:
    """One view's layers: depth (K, s, s) float32 (0 where no hit), albedo (K, s, s, 3) uint8
    sRGB, camera-frame normals (K, s, s, 3) float32 (zero where no hit), the crossing count of
    every ray (s, s) and the layer grid's camera."""

    depth: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    hits: np.ndarray
    camera: Camera


def view_layers(mesh: RenderMesh, camera: Camera, settings: LayerSettings) -> ViewLayers:
    """Ray-cast the layers of `mesh` seen by `camera` on the settings' grid."""
    grid = resized_camera(camera, settings.size, settings.size)
    peeled = peel(mesh.vertices, mesh.faces, grid, settings.count)
    valid = peeled.valid.ravel()
    face = peeled.face.ravel()[valid]
    barycentric = peeled.barycentric.reshape(-1, 3)[valid].astype(np.float64)
    albedo = np.zeros((valid.size, 3), dtype=np.uint8)
    normals = np.zeros((valid.size, 3), dtype=np.float32)
    if face.size:
        colours = mesh.material.colours_at(mesh.faces, face, barycentric)
        albedo[valid] = np.round(np.clip(colours, 0.0, 1.0) * 255.0).astype(np.uint8)
        smooth = np.einsum("nc,ncd->nd", barycentric, mesh.normals[mesh.faces[face]])
        smooth /= np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-12)
        normals[valid] = smooth @ camera.rotation.T
    shape = peeled.depth.shape
    return ViewLayers(peeled.depth, albedo.reshape(*shape, 3), normals.reshape(*shape, 3),
                      peeled.hits, grid)
