"""The rest mesh of a body: one manifold3d union, refined, seams smoothed, and skinning weights.

The union runs once per instance, in the rest pose; every pose then moves these vertices
(`datagen.creatures.posing`), so vertex i corresponds across all poses of an instance.

Skinning weights
    Each vertex's distance to every part's surface gives a soft assignment: part p gets
    ``exp(-(d_p - d_min) / blend)``, a bone the sum of its parts', rows normalized after weights
    under WEIGHT_FLOOR are dropped. A vertex on one part only follows that part's bone rigidly;
    near a seam the bones blend over a few `blend` lengths.
Seams
    Organic bodies get a Taubin (volume-keeping) smoothing of the vertices near a seam (another
    part within `blend`), which rounds the crease of the union into a small fillet; hard-edged
    bodies keep their creases.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import manifold3d as m3
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from datagen.creatures.body import Body

WEIGHT_FLOOR = 1e-3
SEAM_ITERATIONS = 10
TAUBIN = (0.5, -0.53)


@dataclass(frozen=True, eq=False)
class RestMesh:
    """The rest-pose surface [V, 3] / [F, 3] and its skinning weights [V, bones]."""

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray

    @functools.cached_property
    def sparse_weights(self) -> sp.csr_array:
        """The weights as a sparse matrix (most vertices follow one or two bones)."""
        return sp.csr_array(self.weights)

    @property
    def dominant_bone(self) -> np.ndarray:
        """[V] the bone with the largest weight at each vertex."""
        return self.weights.argmax(axis=1)


def union(body: Body) -> m3.Manifold:
    """The union of all parts; ValueError when they do not form one connected solid."""
    solid = m3.Manifold.batch_boolean([part for _, part in body.parts], m3.OpType.Add)
    pieces = len(solid.decompose())
    if pieces != 1:
        raise ValueError(f"the parts form {pieces} separate solids, not one body")
    return solid


def part_distances(body: Body, points: np.ndarray, spacing: float) -> np.ndarray:
    """[V, parts] distance from each point to each part's surface, sampled every `spacing`.

    Points on the union's surface lie on or outside every part, so the unsigned distance to a
    part's surface is the distance to the part."""
    columns = []
    for _, part in body.parts:
        samples = np.asarray(part.refine_to_length(spacing).to_mesh().vert_properties)[:, :3]
        columns.append(cKDTree(samples).query(points)[0])
    return np.column_stack(columns)


def bone_weights(body: Body, distances: np.ndarray, blend: float) -> np.ndarray:
    """[V, bones] skinning weights from part distances (see the module docstring)."""
    soft = np.exp(-(distances - distances.min(axis=1, keepdims=True)) / blend)
    owners = np.array([bone for bone, _ in body.parts])
    weights = np.zeros((len(distances), len(body.bones)))
    np.add.at(weights.T, owners, soft.T)
    weights /= weights.sum(axis=1, keepdims=True)
    weights[weights < WEIGHT_FLOOR] = 0.0
    return weights / weights.sum(axis=1, keepdims=True)


def _umbrella(faces: np.ndarray, n: int) -> sp.csr_array:
    """The uniform Laplacian (mean of the neighbours minus the vertex) of a triangle mesh."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    adjacency = sp.coo_array((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    adjacency = ((adjacency + adjacency.T) > 0).astype(np.float64).tocsr()
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    return sp.diags_array(1.0 / degree) @ adjacency - sp.eye_array(n)


def smooth_seams(vertices: np.ndarray, faces: np.ndarray, distances: np.ndarray,
                 blend: float) -> np.ndarray:
    """Vertices with the union's creases rounded: Taubin steps weighted by seam proximity."""
    second = np.sort(distances, axis=1)[:, 1] if distances.shape[1] > 1 else np.full(
        len(vertices), np.inf)
    near = np.exp(-second / blend)[:, None]
    laplacian = _umbrella(faces, len(vertices))
    smoothed = vertices.copy()
    for _ in range(SEAM_ITERATIONS):
        for factor in TAUBIN:
            smoothed = smoothed + factor * near * (laplacian @ smoothed)
    return smoothed


def rest_mesh(body: Body, edge: float, blend: float) -> RestMesh:
    """Mesh `body` once: union, edges refined to about `edge`, seams, weights (`blend` metres)."""
    mesh = union(body).refine_to_length(edge).to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int32)
    distances = part_distances(body, vertices, edge / 2)
    if body.smooth_seams:
        vertices = smooth_seams(vertices, faces, distances, blend)
    return RestMesh(vertices, faces, bone_weights(body, distances, blend))
