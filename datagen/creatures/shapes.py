"""Solid primitives the families are built from, as manifold3d solids (metres).

Rounded parts are convex hulls of spheres (a capsule is the hull of two spheres, so a limb can
taper), flat parts (wings, fins, ears) are hulls of small spheres on an outline, and hard-edged
parts are boxes. Every primitive is a closed manifold, so their union is one.
"""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d as m3
import numpy as np

# Circle segments of a sphere of radius r: about one segment per SEGMENT_LENGTH of its
# circumference, at least MIN_SEGMENTS (a multiple of 4, so spheres stay symmetric).
SEGMENT_LENGTH = 0.03
MIN_SEGMENTS = 16
MAX_SEGMENTS = 64


def _segments(radius: float) -> int:
    count = int(np.ceil(2 * np.pi * radius / SEGMENT_LENGTH / 4)) * 4
    return int(np.clip(count, MIN_SEGMENTS, MAX_SEGMENTS))


def sphere(center: Sequence[float], radius: float) -> m3.Manifold:
    """A sphere."""
    return m3.Manifold.sphere(float(radius), _segments(radius)).translate(tuple(map(float,
                                                                                  center)))


def capsule(start: Sequence[float], end: Sequence[float], r_start: float,
            r_end: float | None = None) -> m3.Manifold:
    """A (possibly tapered) capsule: the hull of a sphere at each end."""
    return m3.Manifold.batch_hull([sphere(start, r_start),
                                   sphere(end, r_start if r_end is None else r_end)])


def _frame(rotation: np.ndarray | None, center: Sequence[float]) -> list[list[float]]:
    """A 3x4 affine transform: `rotation` (identity when None), then a move to `center`."""
    matrix = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    return np.column_stack([matrix, np.asarray(center, dtype=np.float64)]).tolist()


def ellipsoid(center: Sequence[float], radii: Sequence[float],
              rotation: np.ndarray | None = None) -> m3.Manifold:
    """An ellipsoid with semi-axes `radii` along the columns of `rotation`."""
    unit = m3.Manifold.sphere(1.0, _segments(float(max(radii))))
    return unit.scale(tuple(map(float, radii))).transform(_frame(rotation, center))


def box(center: Sequence[float], size: Sequence[float],
        rotation: np.ndarray | None = None) -> m3.Manifold:
    """A hard-edged box of edge lengths `size` along the columns of `rotation`."""
    cube = m3.Manifold.cube(tuple(map(float, size)), center=True)
    return cube.transform(_frame(rotation, center))


def plate(outline: np.ndarray, thickness: float) -> m3.Manifold:
    """A flat part: the hull of spheres of diameter `thickness` on the outline points [k, 3]
    (a rounded convex polygon: a wing, a fin, an ear)."""
    radius = thickness / 2
    ball = m3.Manifold.sphere(radius, MIN_SEGMENTS)
    return m3.Manifold.batch_hull([ball.translate(tuple(map(float, p))) for p in outline])

