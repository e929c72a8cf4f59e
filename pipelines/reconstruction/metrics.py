"""Reconstruction quality against a ground-truth mesh, as PIFu reports it.

- point-to-surface (P2S): mean distance from points sampled area-uniformly on the
  reconstruction to the ground-truth surface;
- Chamfer: the mean of P2S and the same distance from the ground truth to the reconstruction;
- occupancy IoU at labelled query points: inside the reconstruction by its generalized winding
  number (so an open reconstruction is still judged), against the ground-truth labels.

Distances are exact point-to-triangle distances (libigl) in the meshes' units.
"""

from __future__ import annotations

import igl
import numpy as np
import trimesh

METRICS = ("chamfer", "p2s", "iou")


def surface_distance(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Distance (n,) from each point to the nearest point of the mesh's triangles."""
    squared, _, _ = igl.point_mesh_squared_distance(np.asarray(points, dtype=np.float64),
                                                    np.asarray(mesh.vertices, dtype=np.float64),
                                                    np.asarray(mesh.faces, dtype=np.int64))
    return np.sqrt(squared)


def inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Whether each point lies inside the mesh (generalized winding number above 1/2)."""
    winding = igl.fast_winding_number(np.asarray(mesh.vertices, dtype=np.float64),
                                      np.asarray(mesh.faces, dtype=np.int64),
                                      np.asarray(points, dtype=np.float64))
    return winding > 0.5


def occupancy_iou(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean occupancies (1 when both are empty)."""
    union = np.logical_or(predicted, truth).sum()
    return float(np.logical_and(predicted, truth).sum() / union) if union else 1.0


def reconstruction_metrics(predicted: trimesh.Trimesh, truth: trimesh.Trimesh,
                           query_points: np.ndarray, occupancy: np.ndarray,
                           rng: np.random.Generator, samples: int = 10000) -> dict[str, float]:
    """Chamfer, P2S and occupancy IoU of a reconstruction (see the module docstring), both
    surfaces sampled with `samples` points drawn from `rng`."""
    if len(predicted.faces) == 0:
        raise ValueError("the reconstruction has no faces")
    ours, _ = trimesh.sample.sample_surface(predicted, samples, seed=rng)
    theirs, _ = trimesh.sample.sample_surface(truth, samples, seed=rng)
    p2s = float(surface_distance(ours, truth).mean())
    back = float(surface_distance(theirs, predicted).mean())
    return {"chamfer": (p2s + back) / 2.0, "p2s": p2s,
            "iou": occupancy_iou(inside(predicted, query_points), np.asarray(occupancy) > 0.5)}
