"""Camera sampling and the projection maths every back end and every reader shares.

Convention (OpenCV): camera x points right in the image, y down, z forward (into the scene).
`world_to_camera` is the 4x4 rigid transform from the mesh's frame to that camera frame. Pixel
coordinates put the centre of pixel (column i, row j) at (u, v) = (i, j), so an image of width W
spans u in [-0.5, W - 0.5].

Perspective: (u, v, 1) ~ K @ p_cam (divide by z). Orthographic: (u, v) = K[:2, :2] @ p_cam[:2] +
K[:2, 2], with no division: K's focal terms are then pixels per metre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PROJECTIONS = ("perspective", "orthographic")
PROJECTION_CHOICES = (*PROJECTIONS, "mixed")
UP_AXES = {"z": np.array([0.0, 0.0, 1.0]), "y": np.array([0.0, 1.0, 0.0])}
# Distance of an orthographic camera from the object's centre, in bounding radii: it only has to
# put every point in front of the camera, as the image does not depend on it.
ORTHOGRAPHIC_DISTANCE = 3.0
# Clip planes sit this many bounding radii in front of and behind the centre: beyond the
# sphere so jittered views never clip the object, close enough to keep depth precision.
CLIP_MARGIN = 1.25


@dataclass(frozen=True, eq=False)
class Camera:
    """One sampled view: the matrices every consumer needs plus the draws that made them."""

    projection: str
    width: int
    height: int
    K: np.ndarray
    world_to_camera: np.ndarray
    near: float
    far: float
    azimuth_deg: float
    elevation_deg: float
    distance: float
    fill: float
    target: np.ndarray
    fov_deg: float | None = None
    half_height: float | None = None

    @property
    def rotation(self) -> np.ndarray:
        """World-to-camera rotation (3x3)."""
        return self.world_to_camera[:3, :3]

    @property
    def eye(self) -> np.ndarray:
        """Camera centre in the world frame."""
        return -self.rotation.T @ self.world_to_camera[:3, 3]

    @property
    def camera_to_world(self) -> np.ndarray:
        """Inverse of `world_to_camera`."""
        inverse = np.eye(4)
        inverse[:3, :3] = self.rotation.T
        inverse[:3, 3] = self.eye
        return inverse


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


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World-to-camera (OpenCV axes) of a camera at `eye` looking at `target`, `up` above."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    norm = np.linalg.norm(right)
    if norm < 1e-9:
        raise ValueError("camera looks along the up axis; keep elevations inside (-90, 90)")
    right /= norm
    down = np.cross(forward, right)
    world_to_camera = np.eye(4)
    world_to_camera[:3, :3] = np.stack([right, down, forward])
    world_to_camera[:3, 3] = -world_to_camera[:3, :3] @ eye
    return world_to_camera


def perspective_K(fov_y_deg: float, width: int, height: int) -> np.ndarray:
    """Intrinsics with square pixels, the principal point at the image centre and the vertical
    field of view spanning the full image height."""
    focal = (height / 2.0) / np.tan(np.radians(fov_y_deg) / 2.0)
    return np.array([[focal, 0.0, (width - 1) / 2.0],
                     [0.0, focal, (height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


def orthographic_K(half_height: float, width: int, height: int) -> np.ndarray:
    """Orthographic intrinsics: pixels per metre such that `half_height` metres span half the
    image height, principal point at the centre."""
    scale = (height / 2.0) / half_height
    return np.array([[scale, 0.0, (width - 1) / 2.0],
                     [0.0, scale, (height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


def to_camera(points: np.ndarray, camera: Camera) -> np.ndarray:
    """World points (n, 3) in the camera frame."""
    return points @ camera.rotation.T + camera.world_to_camera[:3, 3]


def project(points: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (n, 2) and z-depths (n,) of world points under `camera`."""
    local = to_camera(np.asarray(points, float), camera)
    depth = local[:, 2]
    planar = local[:, :2] / depth[:, None] if camera.projection == "perspective" else local[:, :2]
    return planar @ camera.K[:2, :2].T + camera.K[:2, 2], depth


def unproject(pixels: np.ndarray, depth: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera-frame points (n, 3) seen at pixel coordinates (n, 2) with z-depths (n,): the
    inverse of `project`, for lifting a depth map back to 3D."""
    x = (pixels[:, 0] - camera.K[0, 2]) / camera.K[0, 0]
    y = (pixels[:, 1] - camera.K[1, 2]) / camera.K[1, 1]
    if camera.projection == "perspective":
        return np.stack([x * depth, y * depth, depth], axis=1)
    return np.stack([x, y, depth], axis=1)


def view_directions(points_camera: np.ndarray, camera: Camera) -> np.ndarray:
    """Unit vectors from camera-frame points (n, 3) toward the camera."""
    if camera.projection == "orthographic":
        return np.broadcast_to([0.0, 0.0, -1.0], points_camera.shape)
    return -points_camera / np.linalg.norm(points_camera, axis=-1, keepdims=True)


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
