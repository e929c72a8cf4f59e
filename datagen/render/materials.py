"""Surface colour of a mesh: its own texture or vertex colours, else a random plausible albedo.

Colours here are sRGB-encoded albedo in [0, 1] (what texture files hold); back ends convert
to linear RGB for lighting with `srgb_to_linear`. UVs follow trimesh: v = 0 at the bottom row
of the texture image.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np
import trimesh
from PIL import Image
from scipy.cluster.vq import kmeans2


@dataclass(frozen=True, eq=False)
class SurfaceMaterial:
    """Diffuse albedo over a mesh: a texture with per-vertex UVs, or per-vertex colours."""

    kind: str
    vertex_colors: np.ndarray | None = None
    texture: np.ndarray | None = None
    uv: np.ndarray | None = None

    def colours_at(self, faces: np.ndarray, face_index: np.ndarray,
                   barycentric: np.ndarray) -> np.ndarray:
        """sRGB albedo (n, 3) at surface points given by face and barycentric coordinates."""
        corners = faces[face_index]
        if self.texture is not None:
            uv = np.einsum("ij,ijk->ik", barycentric, self.uv[corners])
            rgba = trimesh.visual.color.uv_to_interpolated_color(uv, Image.fromarray(self.texture))
            return rgba[:, :3].astype(np.float32) / 255.0
        return np.einsum("ij,ijk->ik", barycentric, self.vertex_colors[corners]).astype(np.float32)


@dataclass(frozen=True)
class AlbedoRanges:
    """Random albedo for meshes without colour: `parts` spatial clusters (k-means over vertex
    positions, so a body gets regions like head, torso, limbs), each one HSV colour."""

    parts: tuple[int, int] = (1, 6)
    saturation: tuple[float, float] = (0.1, 0.7)
    value: tuple[float, float] = (0.3, 0.95)

    def __post_init__(self) -> None:
        if not 1 <= self.parts[0] <= self.parts[1]:
            raise ValueError(f"albedo part count range {self.parts} must be ordered and >= 1")
        for name, (low, high) in (("saturation", self.saturation), ("value", self.value)):
            if not 0.0 <= low <= high <= 1.0:
                raise ValueError(f"albedo {name} range ({low}, {high}) must lie in [0, 1]")


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """Decode sRGB values in [0, 1] to linear RGB (the IEC 61966-2-1 curve)."""
    srgb = np.asarray(srgb, dtype=np.float64)
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Encode linear RGB (clipped to [0, 1]) as sRGB values in [0, 1]."""
    linear = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(linear <= 0.0031308, linear * 12.92, 1.055 * linear ** (1 / 2.4) - 0.055)


def _texture_image(visual: trimesh.visual.TextureVisuals) -> np.ndarray | None:
    """The base-colour image of a textured visual as (h, w, 3) uint8, factor applied."""
    material = visual.material
    image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
    if image is None:
        return None
    pixels = np.asarray(image.convert("RGB"), dtype=np.float64)
    factor = getattr(material, "baseColorFactor", None)
    if factor is not None:
        pixels *= np.asarray(factor[:3], dtype=np.float64) / 255.0
    return np.ascontiguousarray(np.clip(np.round(pixels), 0, 255).astype(np.uint8))


def own_material(mesh: trimesh.Trimesh) -> SurfaceMaterial | None:
    """The mesh's own colour (texture, vertex or face colours, glTF base colour), if any."""
    visual = mesh.visual
    if isinstance(visual, trimesh.visual.TextureVisuals):
        image = _texture_image(visual) if visual.uv is not None else None
        if image is not None:
            return SurfaceMaterial("texture", texture=image, uv=np.asarray(visual.uv, float))
        factor = getattr(visual.material, "baseColorFactor", None)
        if factor is None:
            return None
        colour = np.asarray(factor[:3], dtype=np.float32) / 255.0
        return SurfaceMaterial("vertex_colors", vertex_colors=np.tile(colour, (len(mesh.vertices),
                                                                               1)))
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind in ("vertex", "face"):
        colours = np.asarray(visual.vertex_colors, dtype=np.float32)[:, :3] / 255.0
        return SurfaceMaterial("vertex_colors", vertex_colors=colours)
    return None


def _palette(rng: np.random.Generator, count: int, ranges: AlbedoRanges) -> np.ndarray:
    """`count` random sRGB colours of random hue within the saturation and value ranges."""
    return np.array([colorsys.hsv_to_rgb(rng.random(), rng.uniform(*ranges.saturation),
                                         rng.uniform(*ranges.value)) for _ in range(count)],
                    dtype=np.float32)


def random_albedo(vertices: np.ndarray, rng: np.random.Generator, ranges: AlbedoRanges,
                  parts: np.ndarray | None = None) -> SurfaceMaterial:
    """One random sRGB colour per part: the given per-vertex part labels (a body's arms, legs,
    torso...) or else spatial clusters of the vertices."""
    if parts is None:
        count = min(int(rng.integers(ranges.parts[0], ranges.parts[1] + 1)),
                    len(np.unique(vertices, axis=0)))
        labels = (np.zeros(len(vertices), dtype=np.int64) if count == 1 else
                  kmeans2(np.asarray(vertices, dtype=np.float64), count, minit="++", rng=rng)[1])
    else:
        names, labels = np.unique(parts, return_inverse=True)
        count = len(names)
    return SurfaceMaterial("random", vertex_colors=_palette(rng, count, ranges)[labels])


def mesh_material(mesh: trimesh.Trimesh, rng: np.random.Generator, ranges: AlbedoRanges,
                  parts: np.ndarray | None = None) -> SurfaceMaterial:
    """The mesh's own material when it has one, else a random albedo drawn from `rng`."""
    return own_material(mesh) or random_albedo(np.asarray(mesh.vertices), rng, ranges, parts)
