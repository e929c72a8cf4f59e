"""Peeled depth layers: every crossing of a camera's pixel rays with a triangle mesh, in order.

Layer k of a pixel is the k-th surface its ray meets (entry, exit, entry, exit, ... on a closed
surface), so the space between layers 2i and 2i + 1 (0-based) is inside the object. Rays start
at the pixel centres of the shared camera model (`datagen.geometry.cameras`), so a layer's
depth is the z-depth a rasterizer would give there, for both projections.

Open3D's `RaycastingScene` (Embree inside) lists all hits of a ray in one call. Measured by
`tests/benchmarks/bench_layers.py` on a 13k-vertex anny body at 256 x 256: about 0.1 s per view
with this module's sorting, as fast as Embree through trimesh (embreex) and about 16x faster
than trimesh's pure-NumPy intersector; Open3D is already a dependency, embreex would be one
more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry.cameras import Camera, unproject

# Hits of one ray closer than this (in units of the scene's extent) are one crossing counted
# twice (a ray through a shared edge or vertex hits both triangles).
DUPLICATE_HIT = 1e-7


@dataclass(frozen=True)
class PeeledLayers:
    """The first K crossings of every pixel ray of an (H, W) view.

    Attributes
    ----------
    depth
        (K, H, W) float32 z-depth along the camera axis, 0 where the ray has fewer hits.
    face
        (K, H, W) int64 triangle index of each hit, -1 where none.
    barycentric
        (K, H, W, 3) float32 barycentric coordinates of the hit in its triangle.
    hits
        (H, W) int32 number of crossings of the whole ray (may exceed K).
    """

    depth: np.ndarray
    face: np.ndarray
    barycentric: np.ndarray
    hits: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(K, H, W) bool: where layer k has a hit."""
        return self.face >= 0


def pixel_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """World-frame origins and unit directions (H * W, 3) of the rays through every pixel
    centre, row-major, and the z component of each direction in the camera frame."""
    columns, rows = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    pixels = np.column_stack([columns.ravel(), rows.ravel()]).astype(np.float64)
    near = unproject(pixels, np.full(len(pixels), 1.0), camera)
    if camera.projection == "perspective":
        origins_camera = np.zeros_like(near)
        directions_camera = near / np.linalg.norm(near, axis=1, keepdims=True)
    else:
        origins_camera = near.copy()
        origins_camera[:, 2] = 0.0
        directions_camera = np.broadcast_to([0.0, 0.0, 1.0], near.shape).copy()
    rotation = camera.rotation
    origins = origins_camera @ rotation + camera.eye
    return origins, directions_camera @ rotation


def peel(vertices: np.ndarray, faces: np.ndarray, camera: Camera, layers: int) -> PeeledLayers:
    """The first `layers` crossings of each pixel ray of `camera` with the mesh (world frame).

    Coincident hits (a ray through an edge shared by two triangles) count once."""
    import open3d as o3d

    if layers < 1:
        raise ValueError("need at least one layer")
    vertices = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces, dtype=np.uint32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))
    origins, directions = pixel_rays(camera)
    rays = np.hstack([origins, directions]).astype(np.float32)
    found = {key: value.numpy() for key, value in
             scene.list_intersections(o3d.core.Tensor(rays)).items()}
    ray = found["ray_ids"].astype(np.int64)
    t = found["t_hit"].astype(np.float64)
    primitive = found["primitive_ids"].astype(np.int64)
    uv = found["primitive_uvs"].astype(np.float64)
    order = np.lexsort((t, ray))
    ray, t, primitive, uv = ray[order], t[order], primitive[order], uv[order]
    extent = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 1.0
    repeat = np.r_[False, (ray[1:] == ray[:-1]) & (np.diff(t) <= DUPLICATE_HIT * extent)]
    ray, t, primitive, uv = ray[~repeat], t[~repeat], primitive[~repeat], uv[~repeat]
    n_pixels = camera.width * camera.height
    counts = np.bincount(ray, minlength=n_pixels)
    rank = np.arange(len(ray)) - np.repeat(np.cumsum(counts) - counts, counts)
    keep = rank < layers
    ray, t, primitive, uv, rank = ray[keep], t[keep], primitive[keep], uv[keep], rank[keep]
    camera_z = (directions @ camera.rotation.T)[:, 2]
    depth = np.zeros((layers, n_pixels), dtype=np.float32)
    face = np.full((layers, n_pixels), -1, dtype=np.int64)
    barycentric = np.zeros((layers, n_pixels, 3), dtype=np.float32)
    start_z = ((origins - camera.eye) @ camera.rotation.T)[:, 2]
    depth[rank, ray] = start_z[ray] + t * camera_z[ray]
    face[rank, ray] = primitive
    # Open3D's uv weights vertices 1 and 2 of the triangle; vertex 0 takes the rest.
    barycentric[rank, ray] = np.column_stack([1.0 - uv.sum(axis=1), uv[:, 0], uv[:, 1]])
    shape = (camera.height, camera.width)
    return PeeledLayers(depth.reshape(layers, *shape), face.reshape(layers, *shape),
                        barycentric.reshape(layers, *shape, 3),
                        counts.reshape(shape).astype(np.int32))
