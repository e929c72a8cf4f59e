"""Surface reconstruction from unoriented points: normals are estimated (Open3D) and oriented,
then "poisson" or "ball_pivoting" (Open3D), "apss" (MeshLab's algebraic point set surfaces) or
"marching_cubes" (scikit-image, on an implicit fitted to the oriented points)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import open3d as o3d
import pymeshlab
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from datagen.geometry import fibonacci_sphere
from pipelines.evaluation.baselines import BaselineFailure, as_points

RECONSTRUCTIONS = ("poisson", "ball_pivoting", "apss", "marching_cubes")
# Neighbours used to estimate and orient normals.
_NORMAL_NEIGHBOURS = 16
# Grid cells along the longest side for the implicit marching-cubes surface.
_GRID = 48
# MeshLab's APSS grid resolution: its implicit is undefined at grid nodes with no point within
# the filter radius, and at 48 cells it kept only a patch of a 13k-vertex body (at 200 all of
# it, in about 1 s).
_APSS_GRID = 200
# Cameras voting on a surface sample's orientation, at this many bounding radii from its
# centre, and the hidden-point-removal radius (in bounding radii): on a winged creature's surface
# sample 100-1000 radii gave 97.6% outward normals, 10 and 10000 gave 86% and 83%.
_VIEWS = 32
_CAMERA_DISTANCE = 3.0
_HPR_RADIUS = 300.0
# How `oriented_normals` orients a volume-filling cloud and a surface sample, part of the
# reconstruction baselines' cache key: change a rule's name when its computation changes.
ORIENTATION = {True: "away from the neighbours' centroid", False: f"toward {_VIEWS} views"}


def reconstruct_surface(points: np.ndarray, method: str, *,
                        fills_volume: bool) -> tuple[np.ndarray, np.ndarray]:
    """Triangle surface (V, F) from points with estimated, outward-oriented normals.

    - "poisson": Open3D screened Poisson (depth 7), cropped to the points' bounding box.
    - "ball_pivoting": Open3D ball pivoting with radii 1.5, 3 and 6 mean neighbour spacings.
    - "apss": MeshLab's algebraic point set surfaces, marched on a grid.
    - "marching_cubes": scikit-image marching cubes of the signed distance to the nearest
      oriented point, its sign (and, near the points, its value) from Hoppe et al. 1992's
      tangent-plane distance n_j . (x - p_j).

    `fills_volume` says whether the points fill the shape's volume (a tet mesh's vertices, as
    the evaluator gives) or sample only its surface; it picks the orientation rule (see
    `oriented_normals`).
    """
    if method not in RECONSTRUCTIONS:
        raise ValueError(f"method must be one of {RECONSTRUCTIONS}, got {method!r}")
    points = as_points(points)
    normals = oriented_normals(points, fills_volume=fills_volume)
    build: dict[str, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]] = {
        "poisson": _poisson, "ball_pivoting": _ball_pivoting, "apss": _apss,
        "marching_cubes": _implicit_marching_cubes,
    }
    V, F = build[method](points, normals)
    if len(F) == 0:
        raise BaselineFailure(method, "the reconstruction produced no triangles")
    return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)


def oriented_normals(points: np.ndarray, *, fills_volume: bool) -> np.ndarray:
    """PCA normals of `_NORMAL_NEIGHBOURS` neighbours, each turned to point out of the shape.

    A point on the boundary of a cloud that fills a volume has its neighbours on the inner
    side, so each normal points away from its neighbours' centroid: a local rule, right for
    about 94% of the boundary points of anny bodies. Propagating one orientation over the
    k-nearest-neighbour graph (Open3D's consistent tangent plane) got 25% of them wrong on
    such a cloud, as the graph links the boundary through the interior, and a single global
    sign then flipped whole bodies.

    A surface sample has no inner side (the centroid falls outward on concave parts), and
    propagation mixes up the two faces of thin parts (80% right on a winged creature), so its
    normals face the viewpoints that see them (`_visible_orientation`: 98% there).
    """
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(_NORMAL_NEIGHBOURS))
    normals = np.asarray(cloud.normals)
    if not fills_volume:
        return _visible_orientation(cloud, points, normals)
    _, neighbours = cKDTree(points).query(points, _NORMAL_NEIGHBOURS)
    away = points - points[neighbours].mean(axis=1)
    return np.where(np.einsum("ij,ij->i", normals, away)[:, None] >= 0, normals, -normals)


def _visible_orientation(cloud: o3d.geometry.PointCloud, points: np.ndarray,
                         normals: np.ndarray) -> np.ndarray:
    """Normals turned toward the viewpoints that see their points, by a vote over
    `_VIEWS` cameras on a sphere (Open3D's hidden point removal, Katz et al. 2007); a point no
    camera sees takes the orientation of its nearest seen point's normal."""
    centre = (points.max(axis=0) + points.min(axis=0)) / 2
    radius = float(np.linalg.norm(points - centre, axis=1).max())
    votes = np.zeros(len(points))
    seen = np.zeros(len(points), dtype=bool)
    for direction in fibonacci_sphere(_VIEWS):
        camera = centre + _CAMERA_DISTANCE * radius * direction
        _, visible = cloud.hidden_point_removal(camera, _HPR_RADIUS * radius)
        visible = np.asarray(visible, dtype=np.int64)
        votes[visible] += np.sign(np.einsum("ij,ij->i", normals[visible],
                                            camera - points[visible]))
        seen[visible] = True
    if not seen.any():
        raise BaselineFailure("normals", "no point of the cloud is visible from outside it")
    oriented = normals * np.where(votes >= 0, 1.0, -1.0)[:, None]
    if not seen.all():
        _, nearest = cKDTree(points[seen]).query(points[~seen])
        agree = np.einsum("ij,ij->i", oriented[~seen], oriented[seen][nearest])
        oriented[~seen] *= np.where(agree >= 0, 1.0, -1.0)[:, None]
    return oriented


def _open3d_cloud(points: np.ndarray, normals: np.ndarray) -> o3d.geometry.PointCloud:
    """An Open3D point cloud with the given normals."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    return cloud


def _open3d_arrays(mesh: o3d.geometry.TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of an Open3D mesh."""
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def _poisson(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface, cropped to the (slightly enlarged) points' bounding box."""
    cloud = _open3d_cloud(points, normals)
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(cloud, depth=7)
    box = cloud.get_axis_aligned_bounding_box()
    return _open3d_arrays(mesh.crop(box.scale(1.05, box.get_center())))


def _ball_pivoting(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ball-pivoting surface with radii from the mean neighbour spacing."""
    spacing = float(cKDTree(points).query(points, 2)[0][:, 1].mean())
    radii = o3d.utility.DoubleVector([1.5 * spacing, 3 * spacing, 6 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        _open3d_cloud(points, normals), radii)
    return _open3d_arrays(mesh)


def _apss(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MeshLab's APSS implicit surface, extracted by its marching cubes."""
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=points, v_normals_matrix=normals))
    meshes.generate_marching_cubes_apss(resolution=_APSS_GRID)
    surface = meshes.current_mesh()
    return surface.vertex_matrix(), surface.face_matrix()


def _implicit_marching_cubes(points: np.ndarray,
                             normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of the signed distance to the nearest oriented point."""
    low, high = points.min(axis=0), points.max(axis=0)
    pad = 0.1 * (high - low).max()
    step = (high - low + 2 * pad).max() / _GRID
    axes = [np.arange(low[d] - pad, high[d] + pad + step, step) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    distance, nearest = cKDTree(points).query(grid)
    plane = np.einsum("ij,ij->i", normals[nearest], grid - points[nearest])
    field = np.where(distance < 2 * step, plane, np.sign(plane) * distance)
    shape = tuple(len(a) for a in axes)
    try:
        V, F, _, _ = marching_cubes(field.reshape(shape), level=0.0, spacing=(step,) * 3)
    except (ValueError, RuntimeError) as err:
        raise BaselineFailure("marching_cubes", f"no zero level set: {err}") from err
    return V + np.array([a[0] for a in axes]), F
