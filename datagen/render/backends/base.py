"""The back-end-neutral rendering interface and the registry of back ends.

A back end turns (mesh, camera, lights, environment) into a `RenderedView`. It draws nothing
at random except what `seed` decides (the path tracer's samples): cameras and lights are drawn
before a back end is chosen, so every back end sees the same ones. Back ends are imported only
when asked for, because importing them configures process-wide state (the OpenGL platform,
the Mitsuba variant).
"""

from __future__ import annotations

import importlib
from contextlib import AbstractContextManager
from dataclasses import dataclass
from functools import cache
from typing import Protocol

import numpy as np
import trimesh
from threadpoolctl import ThreadpoolController

from datagen.geometry.cameras import Camera, view_directions
from datagen.render.lights import Environment, Light
from datagen.render.materials import SurfaceMaterial

BACKENDS = {
    "pyrender": "datagen.render.backends.raster:RasterBackend",
    "mitsuba": "datagen.render.backends.pathtrace:PathTraceBackend",
}


@dataclass(frozen=True, eq=False)
class RenderMesh:
    """What a back end needs of a mesh: geometry, smooth vertex normals and the albedo."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    material: SurfaceMaterial

    @classmethod
    def from_trimesh(cls, mesh: trimesh.Trimesh, material: SurfaceMaterial) -> RenderMesh:
        """The arrays of a trimesh, with smooth normals, and its material."""
        return cls(np.asarray(mesh.vertices, dtype=np.float64),
                   np.asarray(mesh.faces, dtype=np.int64), smooth_normals(mesh), material)


def smooth_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    """Angle-weighted vertex normals shared by all vertices at one position, so triangle soups
    (STL) and UV seams shade smoothly instead of showing every face."""
    unique, inverse = np.unique(mesh.vertices, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    angles = np.nan_to_num(mesh.face_angles)
    merged = trimesh.geometry.weighted_vertex_normals(len(unique), inverse[mesh.faces],
                                                      mesh.face_normals, angles)
    return np.nan_to_num(merged)[inverse]


@dataclass(frozen=True, eq=False)
class RenderedView:
    """One image and its geometry buffers, all (H, W[, C]).

    rgb: uint8 sRGB over a black background (premultiplied by coverage); alpha: uint8 pixel
    coverage; depth: float32 z-depth in metres along the camera axis, 0 where nothing is hit;
    normals: float32 unit shading normals in the camera frame (OpenCV axes), turned to face the
    camera, 0 where nothing is hit.
    """

    rgb: np.ndarray
    alpha: np.ndarray
    depth: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class RenderSettings:
    """Back-end knobs that change pixels but not the scene: path-tracer samples per pixel and
    path length (the rasterizer ignores both)."""

    spp: int = 16
    max_depth: int = 4

    def __post_init__(self) -> None:
        if self.spp < 1 or self.max_depth < 1:
            raise ValueError("samples per pixel and path depth must be at least 1")


class Backend(Protocol):
    """A renderer. `load` makes a mesh current; `render` draws it from one camera."""

    name: str

    def describe(self) -> str:
        """Library, version and mode, for provenance in every row."""
        ...

    def load(self, mesh: RenderMesh) -> None: ...

    def render(self, camera: Camera, lights: list[Light], environment: Environment,
               seed: int) -> RenderedView: ...


@cache
def make_backend(name: str, settings: RenderSettings) -> Backend:
    """The back end `name`, made once per process and reused (GL contexts, JIT kernels)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown renderer {name!r}; choose one of {sorted(BACKENDS)}")
    module, attribute = BACKENDS[name].split(":")
    return getattr(importlib.import_module(module), attribute)(settings)


@cache
def _threadpools() -> ThreadpoolController:
    return ThreadpoolController()


def single_threaded_blas() -> AbstractContextManager:
    """A context in which NumPy's BLAS runs on one thread. Shading multiplies tall, thin
    matrices (n x 3 by 3 x 3), where BLAS threads only contend with the renderer's own threads:
    measured 0.5 ms on one thread against 17 ms on two, on a loaded 2-core machine."""
    return _threadpools().limit(limits=1, user_api="blas")


def face_camera(normals: np.ndarray, points: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera-frame normals (n, 3) at camera-frame points (n, 3) made unit length and turned
    toward the camera, so a back face seen through an opening shows its visible side."""
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    unit = normals / np.where(length > 0, length, 1.0)
    toward = view_directions(points, camera)
    return unit * np.where(np.einsum("ij,ij->i", unit, toward) < 0, -1.0, 1.0)[:, None]
