"""Random cameras for the render stage: ranges, views drawn from a seeded generator, and the
cameras they give (the camera model itself is `datagen.geometry.cameras`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry.cameras import (
    ORTHOGRAPHIC_DISTANCE,
    PROJECTIONS,
    Camera,
    look_at,
    orthographic_K,
    perspective_K,
)

PROJECTION_CHOICES = (*PROJECTIONS, "mixed")
UP_AXES = {"z": np.array([0.0, 0.0, 1.0]), "y": np.array([0.0, 1.0, 0.0])}
# Clip planes sit this many bounding radii in front of and behind the centre: beyond the
# sphere so jittered views never clip the object, close enough to keep depth precision.
CLIP_MARGIN = 1.25


@dataclass(frozen=True)
class CameraRanges:
    """The ranges cameras are drawn from; angles in degrees, sizes relative to the object.

    `fill` is the share of the image height that the object's bounding sphere spans, `jitter`
    the standard deviation of the look-at point around the centre in bounding radii.
    """

    projection: str = "mixed"
    orthographic_share: float = 0.5
    elevation_deg: tuple[float, float] = (-15.0, 45.0)
    fov_deg: tuple[float, float] = (30.0, 60.0)
    fill: tuple[float, float] = (0.6, 0.9)
    jitter: float = 0.03
    up: str = "z"

    def __post_init__(self) -> None:
        if self.projection not in PROJECTION_CHOICES:
            raise ValueError(f"projection must be one of {PROJECTION_CHOICES}, "
                             f"not {self.projection!r}")
        if self.up not in UP_AXES:
            raise ValueError(f"up axis must be one of {sorted(UP_AXES)}, not {self.up!r}")
        _check_range("elevation", self.elevation_deg, -89.0, 89.0)
        _check_range("field of view", self.fov_deg, 1.0, 150.0)
        _check_range("fill", self.fill, 0.01, 1.0)
        if not 0.0 <= self.orthographic_share <= 1.0:
            raise ValueError("orthographic share must lie in [0, 1]")
        if not 0.0 <= self.jitter <= 0.5:
            raise ValueError("look-at jitter must lie in [0, 0.5] bounding radii")


def _check_range(name: str, bounds: tuple[float, float], low: float, high: float) -> None:
    """Raise a one-line ValueError unless low <= bounds[0] <= bounds[1] <= high."""
    if not low <= bounds[0] <= bounds[1] <= high:
        raise ValueError(f"{name} range {bounds} must be ordered and within [{low}, {high}]")


def orbit_direction(azimuth: float, elevation: float, up: str) -> np.ndarray:
    """Unit vector at (azimuth, elevation) in radians about the up axis; azimuth 0 lies on the
    first horizontal axis (x for z-up, z for y-up), counter-clockwise seen from above."""
    up_vector = UP_AXES[up]
    first = np.array([1.0, 0.0, 0.0]) if up == "z" else np.array([0.0, 0.0, 1.0])
    second = np.cross(up_vector, first)
    horizontal = np.cos(azimuth) * first + np.sin(azimuth) * second
    return np.cos(elevation) * horizontal + np.sin(elevation) * up_vector


def perspective_distance(radius: float, fov_deg: float, fill: float) -> float:
    """Distance at which a sphere of `radius` spans `fill` of the image height."""
    half_angle = np.arctan(fill * np.tan(np.radians(fov_deg) / 2.0))
    return float(radius / np.sin(half_angle))


@dataclass(frozen=True)
class _ViewDraws:
    """Per-view uniform draws, taken in one fixed order so the stream never depends on which
    projection a view gets."""

    orthographic: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    fov: np.ndarray
    fill: np.ndarray
    jitter: np.ndarray


def _draw_views(rng: np.random.Generator, n_views: int, ranges: CameraRanges) -> _ViewDraws:
    share = {"perspective": 0.0, "orthographic": 1.0}.get(ranges.projection,
                                                         ranges.orthographic_share)
    return _ViewDraws(
        orthographic=rng.random(n_views) < share,
        # Stratified over the full circle: view i lies in the i-th of n equal sectors.
        azimuth=2.0 * np.pi * (np.arange(n_views) + rng.random(n_views)) / n_views,
        elevation=np.radians(rng.uniform(*ranges.elevation_deg, n_views)),
        fov=rng.uniform(*ranges.fov_deg, n_views),
        fill=rng.uniform(*ranges.fill, n_views),
        jitter=rng.normal(size=(n_views, 3)),
    )


def sample_cameras(rng: np.random.Generator, center: np.ndarray, radius: float, n_views: int,
                   width: int, height: int, ranges: CameraRanges) -> list[Camera]:
    """Draw `n_views` cameras around a bounding sphere, every choice from `rng`."""
    if n_views < 1 or width < 1 or height < 1:
        raise ValueError("need at least one view and a positive image size")
    draws = _draw_views(rng, n_views, ranges)
    cameras = []
    for i in range(n_views):
        target = center + ranges.jitter * radius * draws.jitter[i]
        fill = float(draws.fill[i])
        if draws.orthographic[i]:
            distance = ORTHOGRAPHIC_DISTANCE * radius
            half_height = radius / fill
            K, fov, projection = orthographic_K(half_height, width, height), None, "orthographic"
        else:
            fov = float(draws.fov[i])
            distance = perspective_distance(radius, fov, fill)
            K, half_height, projection = perspective_K(fov, width, height), None, "perspective"
        direction = orbit_direction(draws.azimuth[i], draws.elevation[i], ranges.up)
        eye = center + distance * direction
        cameras.append(Camera(
            projection=projection,
            width=width,
            height=height,
            K=K,
            world_to_camera=look_at(eye, target, UP_AXES[ranges.up]),
            near=max(distance - CLIP_MARGIN * radius, 0.05 * radius),
            far=distance + CLIP_MARGIN * radius,
            azimuth_deg=float(np.degrees(draws.azimuth[i])),
            elevation_deg=float(np.degrees(draws.elevation[i])),
            distance=float(distance),
            fill=fill,
            target=target,
            fov_deg=fov,
            half_height=half_height,
        ))
    return cameras
