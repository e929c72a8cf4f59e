"""Training-time augmentation of supervision samples: random point subsets with their KNN
pairs and labels recomputed from the stored full L (as the official loader draws a fresh subset
of the tet vertices per item), optionally of a random size and with a density that drifts across
the shape (a reconstruction's points are not spread like a tet mesh's vertices), rotation about
the up axis and uniform scaling.

Rotation and scaling leave the normalized labels unchanged: L scales with length and M^-1 with
length^-3, and both are stored divided by a per-shape scale, so only the points move.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from datagen.geometry import knn_pairs
from pipelines.data.sample import Sample, full_L_values


@dataclass(frozen=True)
class Augmentation:
    """What changes a training sample each step.

    Attributes
    ----------
    point_subset
        Points drawn at random (without replacement) per shape and step; None keeps the stored
        cloud. A shape with fewer points keeps all of them.
    density_jitter
        With a point subset, s > 0 draws its size uniformly in [(1 - s) n, n] and its points
        with a density that grows exp(4 s)-fold along a random direction across the shape.
    rotate_up
        Rotate by a uniform random angle about the z axis (the characters' up axis).
    scale_jitter
        Scale by a uniform factor in [1 - scale_jitter, 1 + scale_jitter].
    """

    point_subset: int | None = None
    rotate_up: bool = False
    scale_jitter: float = 0.0
    density_jitter: float = 0.0

    def __post_init__(self) -> None:
        if self.point_subset is not None and self.point_subset < 2:
            raise ValueError("a point subset needs at least 2 points")
        if not 0.0 <= self.scale_jitter < 1.0:
            raise ValueError("scale jitter must lie in [0, 1)")
        if not 0.0 <= self.density_jitter < 1.0:
            raise ValueError("density jitter must lie in [0, 1)")
        if self.density_jitter > 0 and self.point_subset is None:
            raise ValueError("density jitter varies the point subset; give a point subset size")

    @property
    def needs_full_L(self) -> bool:
        return self.point_subset is not None


def subset(sample: Sample, size: int, rng: np.random.Generator,
           density_jitter: float = 0.0) -> Sample:
    """`sample` restricted to `size` random points (fewer and unevenly spread with
    `density_jitter`, see `Augmentation`): their own KNN pairs, L at them looked up in the full
    L, W = [L != 0], and their inverse masses."""
    n, k = sample.knn.shape
    odds = None
    if density_jitter > 0:
        size = int(rng.integers(round((1.0 - density_jitter) * size), size + 1))
        direction = rng.normal(size=3)
        along = sample.points @ (direction / np.linalg.norm(direction))
        spread = 2.0 * (along - along.min()) / max(float(np.ptp(along)), 1e-12) - 1.0
        odds = np.exp(2.0 * density_jitter * spread)
        odds /= odds.sum()
    if size >= n:
        return sample
    chosen = np.sort(rng.choice(n, size=size, replace=False, p=odds))
    points = sample.points[chosen]
    knn = knn_pairs(points, min(k, size - 1))
    L = full_L_values(sample, chosen, chosen[knn])
    return replace(sample, points=points, knn=knn, L=L, W=(L != 0).astype(np.float32),
                   inv_mass=sample.inv_mass[chosen])


def move(points: np.ndarray, augmentation: Augmentation, rng: np.random.Generator
         ) -> np.ndarray:
    """The points rotated about z and scaled as `augmentation` asks."""
    out = np.asarray(points, dtype=np.float64)
    if augmentation.rotate_up:
        out = turn_about_up(out, rng.uniform(0.0, 2.0 * np.pi))
    if augmentation.scale_jitter > 0:
        out = out * rng.uniform(1.0 - augmentation.scale_jitter, 1.0 + augmentation.scale_jitter)
    return out.astype(np.float32)


def turn_about_up(points: np.ndarray, angle: float) -> np.ndarray:
    """`points` [n, 3] rotated by `angle` radians about the z (up) axis, in their own dtype."""
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=points.dtype)
    return points @ rotation.T
