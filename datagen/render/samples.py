"""Training samples of the pixel-aligned implicit reconstructor, in the mesh's own frame.

Query points are PIFu's mixture: surface points pushed off by Gaussian noise (one share per
sigma, sigmas in bounding radii) plus uniform points, in the padded bounding box or in the cube
around the bounding sphere (`uniform_region`); with
`balanced`, PIFu's balance too: a pool several times larger is drawn and half of the kept
points are inside, half outside (as far as the pool allows). Their
inside/outside label thresholds the generalized winding number at 1/2 (libigl's fast
approximation), which is exact for closed surfaces and degrades gracefully on open or
self-intersecting ones. Surface points carry their interpolated normal and the albedo there
(the texture branch's target).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import igl
import numpy as np
import trimesh

from datagen.geometry.errors import InputError
from datagen.render.materials import SurfaceMaterial

NEAR_SURFACE, UNIFORM = 0, 1
# Where the uniform query points lie: "sphere", the cube of half side SPHERE_CUBE radii about
# the bounding sphere's centre, covers every depth the reconstructor queries (its grid is the
# crop's cube, at most 1.2 radii from the centre), so nothing it evaluates is unsupervised;
# "bbox", the padded bounding box, leaves the depths in front of and behind a flat body
# unlabelled, and a network trained so extrudes the silhouette through them.
UNIFORM_REGIONS = ("sphere", "bbox")
SPHERE_CUBE = 1.25
# A balanced draw keeps query_points of a pool this many times larger.
BALANCE_POOL = 4


@dataclass(frozen=True)
class SampleRanges:
    """How many points of each kind, and the offset scales (fractions of the bounding radius)."""

    query_points: int = 20000
    uniform_fraction: float = 0.1
    sigmas: tuple[float, ...] = (0.01, 0.05)
    bbox_padding: float = 0.05
    uniform_region: str = "sphere"
    surface_points: int = 10000
    balanced: bool = False

    def __post_init__(self) -> None:
        if self.query_points < 1 or self.surface_points < 1:
            raise ValueError("query and surface point counts must be at least 1")
        if not 0.0 <= self.uniform_fraction <= 1.0:
            raise ValueError("uniform fraction must lie in [0, 1]")
        if not self.sigmas or min(self.sigmas) <= 0:
            raise ValueError("give at least one positive sigma")
        if self.bbox_padding < 0:
            raise ValueError("bounding-box padding must be >= 0")
        if self.uniform_region not in UNIFORM_REGIONS:
            raise ValueError(f"uniform region must be one of {UNIFORM_REGIONS}, not "
                             f"{self.uniform_region!r}")


@dataclass(frozen=True, eq=False)
class ReconSamples:
    """One mesh's samples; `kind` is NEAR_SURFACE or UNIFORM per query point."""

    query_points: np.ndarray
    kind: np.ndarray
    winding: np.ndarray
    occupancy: np.ndarray
    surface_points: np.ndarray
    surface_normals: np.ndarray
    surface_rgb: np.ndarray


def winding_numbers(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalized winding number of the surface at each point (1 inside, 0 outside)."""
    return igl.fast_winding_number(np.asarray(mesh.vertices, dtype=np.float64),
                                   np.asarray(mesh.faces, dtype=np.int64),
                                   np.asarray(points, dtype=np.float64))


def query_points(mesh: trimesh.Trimesh, radius: float, rng: np.random.Generator,
                 ranges: SampleRanges) -> tuple[np.ndarray, np.ndarray]:
    """Near-surface and uniform query points (n, 3) and their kinds (n,)."""
    n_uniform = int(round(ranges.query_points * ranges.uniform_fraction))
    n_near = ranges.query_points - n_uniform
    surface, _ = trimesh.sample.sample_surface(mesh, n_near, seed=rng)
    sigma = np.asarray(ranges.sigmas)[np.arange(n_near) % len(ranges.sigmas)] * radius
    near = surface + rng.normal(size=(n_near, 3)) * sigma[:, None]
    low, high = mesh.bounds
    if ranges.uniform_region == "sphere":
        center = (low + high) / 2.0
        low, high = center - SPHERE_CUBE * radius, center + SPHERE_CUBE * radius
    else:
        pad = ranges.bbox_padding * (high - low)
        low, high = low - pad, high + pad
    uniform = rng.uniform(low, high, size=(n_uniform, 3))
    kind = np.repeat(np.array([NEAR_SURFACE, UNIFORM], dtype=np.int8), [n_near, n_uniform])
    return np.concatenate([near, uniform]), kind


def surface_samples(mesh: trimesh.Trimesh, normals: np.ndarray, material: SurfaceMaterial,
                    rng: np.random.Generator,
                    count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform surface points with interpolated unit normals and sRGB albedo."""
    points, faces, barycentric = trimesh.sample.sample_surface(mesh, count, seed=rng,
                                                               return_barycentric=True)
    corners = mesh.faces[faces]
    interpolated = np.einsum("ij,ijk->ik", barycentric, normals[corners])
    length = np.linalg.norm(interpolated, axis=1, keepdims=True)
    interpolated /= np.where(length > 0, length, 1.0)
    return points, interpolated, material.colours_at(mesh.faces, faces, barycentric)


def balanced_subset(inside: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of `count` points, half inside and half outside where there are enough
    of each (the side that runs short is made up from the other)."""
    inner, outer = np.flatnonzero(inside), np.flatnonzero(~inside)
    n_in = min(len(inner), max(count // 2, count - len(outer)))
    chosen = [rng.choice(inner, n_in, replace=False),
              rng.choice(outer, min(count - n_in, len(outer)), replace=False)]
    return np.sort(np.concatenate(chosen))


def recon_samples(mesh: trimesh.Trimesh, normals: np.ndarray, material: SurfaceMaterial,
                  radius: float, rng: np.random.Generator, ranges: SampleRanges) -> ReconSamples:
    """All reconstructor samples of one mesh; raises InputError when it encloses no volume."""
    pool = replace(ranges, query_points=ranges.query_points * BALANCE_POOL) \
        if ranges.balanced else ranges
    points, kind = query_points(mesh, radius, rng, pool)
    winding = winding_numbers(mesh, points)
    if ranges.balanced:
        keep = balanced_subset(winding > 0.5, ranges.query_points, rng)
        points, kind, winding = points[keep], kind[keep], winding[keep]
    occupancy = winding > 0.5
    if not occupancy.any():
        raise InputError("samples", "the surface encloses no volume: no query point has "
                         "winding number above 1/2 (a flat or inside-out mesh?)")
    surface, surface_normals, rgb = surface_samples(mesh, normals, material, rng,
                                                    ranges.surface_points)
    return ReconSamples(points, kind, winding, occupancy, surface, surface_normals, rgb)
