"""The camera model every renderer and every image reader shares, and its projection maths.

Convention (OpenCV): camera x points right in the image, y down, z forward (into the scene).
`world_to_camera` is the 4x4 rigid transform from the mesh's frame to that camera frame. Pixel
coordinates put the centre of pixel (column i, row j) at (u, v) = (i, j), so an image of width W
spans u in [-0.5, W - 0.5].

Perspective: (u, v, 1) ~ K @ p_cam (divide by z). Orthographic: (u, v) = K[:2, :2] @ p_cam[:2] +
K[:2, 2], with no division: K's focal terms are then pixels per metre.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

PROJECTIONS = ("perspective", "orthographic")
# Distance of an orthographic camera from the object's centre, in bounding radii: it only has to
# put every point in front of the camera, as the image does not depend on it.
ORTHOGRAPHIC_DISTANCE = 3.0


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


def resized_camera(camera: Camera, width: int, height: int) -> Camera:
    """The same camera imaging onto a width x height grid over the same field of view: pixel
    (u, v) of the original lands at ((u + 1/2) s_x - 1/2, (v + 1/2) s_y - 1/2)."""
    sx, sy = width / camera.width, height / camera.height
    affine = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return dataclasses.replace(camera, K=affine @ camera.K, width=width, height=height)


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
