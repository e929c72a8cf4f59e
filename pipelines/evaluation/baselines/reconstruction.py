"""Reconstruction baselines: surface reconstruction -> fTetWild -> libigl cotangent and
barycentric operators -> BBW on the tet mesh, the weights carried back to the input points by
barycentric interpolation in the tet that contains each point (or the nearest one).

`reconstruct_tets` builds a shape's `TetReconstruction` once; its `weights` then solves BBW for
any handle set. fTetWild runs through `datagen.geometry`, the same isolated, timed-out child
process that makes the ground truth, so a crash or hang in it fails one baseline, not the run.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from datagen.geometry import InputError, TetParams, piece_labels, tet_operators
from pipelines.deform.bbw import BBWConvergenceError, bbw_weights
from pipelines.deform.handles import handle_regions
from pipelines.evaluation.baselines import BaselineFailure, as_points
from pipelines.evaluation.baselines.surfaces import reconstruct_surface
from pipelines.inference.assemble import energy_matrix

# Candidate tets (nearest centroids) searched for the one containing a point.
_TET_CANDIDATES = 16
# fTetWild settings for the baselines' tet meshes: the fast preset measured in DEPENDENCIES.md
# (a coarse mesh is enough to carry weights back to the points).
TETWILD = TetParams(edge_length_fac=0.07, epsilon=2e-3, stop_energy=20.0, num_opt_iter=20)
# Seconds fTetWild may take on one reconstructed surface before the baseline fails (20-90 s is
# usual on this 2-core machine; an APSS surface of a creature ran past 9 min).
TETWILD_TIMEOUT = 300.0


@dataclass(frozen=True)
class TetReconstruction:
    """A reconstruction baseline's tet mesh, its energy, and where the input points lie in it.

    Built once per shape by `reconstruct_tets`; `weights` then solves BBW for any handle set.

    Attributes
    ----------
    method : the reconstruction's name (for failures).
    points : [n, 3] input points the weights are wanted on.
    vertices, tets : the fTetWild mesh, [m, 3] and [t, 4], every vertex used by a tet.
    energy : [m, m] A = L M^-1 L + eps from libigl's cotangent L and barycentric masses.
    component : [m] connected-component label of each vertex (vertices sharing a tet connect).
    point_tets, point_bary : each point's containing (or nearest) tet and its barycentric
        coordinates there (see `tet_interpolation`).
    """

    method: str
    points: np.ndarray
    vertices: np.ndarray
    tets: np.ndarray
    energy: sp.csr_matrix
    component: np.ndarray
    point_tets: np.ndarray
    point_bary: np.ndarray

    def weights(self, handles: np.ndarray, tol: float = 1e-5, max_iter: int = 100,
                workers: int | None = None, pin: int = 1) -> np.ndarray:
        """BBW weights [n, h] on the input points for handles given as point indices.

        Each handle becomes its nearest tet vertex (see `handle_vertices`), pinned with the
        `pin` - 1 tet vertices nearest its point (see `handle_regions`). Only the connected
        components of the tet mesh that hold a handle are solved (floating debris of the
        reconstruction has no handle and no weights); a point whose tet lies in a dropped
        component is interpolated in the nearest tet of a kept one. Rows sum to one.
        """
        handles = np.asarray(handles, dtype=np.int64)
        if len(handles) > len(self.vertices):
            raise BaselineFailure(self.method, f"the tet mesh has {len(self.vertices)} vertices, "
                                               f"fewer than the {len(handles)} handles")
        regions = handle_regions(self.vertices, self.points[handles], pin)
        chosen = np.array([region[0] for region in regions])
        kept = np.isin(self.component, self.component[chosen])
        kept_ids = np.flatnonzero(kept)
        local = np.cumsum(kept) - 1
        local_regions = [local[region[self.component[region] == self.component[region[0]]]]
                         for region in regions]
        try:
            kept_weights = bbw_weights(self.energy[kept_ids][:, kept_ids], local[chosen], tol,
                                       max_iter, workers, regions=local_regions)
        except (ValueError, BBWConvergenceError) as err:
            raise BaselineFailure(self.method, f"BBW failed on its tet mesh: {err}") from err
        vertex_weights = np.zeros((len(self.vertices), len(handles)))
        vertex_weights[kept_ids] = kept_weights
        tet_ids, bary = self._kept_interpolation(kept[self.tets[:, 0]])
        weights = np.einsum("nc,nch->nh", bary, vertex_weights[self.tets[tet_ids]])
        return weights / weights.sum(axis=1, keepdims=True)

    def _kept_interpolation(self, kept_tet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each point's tet and barycentric coordinates, re-found among the kept tets for the
        points whose tet was dropped."""
        moved = ~kept_tet[self.point_tets]
        if not moved.any():
            return self.point_tets, self.point_bary
        kept_ids = np.flatnonzero(kept_tet)
        found, bary = tet_interpolation(self.points[moved], self.vertices,
                                        self.tets[kept_ids])
        tet_ids, all_bary = self.point_tets.copy(), self.point_bary.copy()
        tet_ids[moved], all_bary[moved] = kept_ids[found], bary
        return tet_ids, all_bary


def reconstruct_tets(points: np.ndarray, sample: np.ndarray, method: str, *,
                     fills_volume: bool, eps: float = 1e-8,
                     cache_dir: Path | None = None) -> TetReconstruction:
    """Reconstruct a surface from `sample`, tetrahedralize it, and locate `points`.

    Parameters
    ----------
    points : [n, 3] points the weights are wanted on (they may fill the volume).
    sample : [s, 3] unoriented points the surface is reconstructed from (see
        `reconstruct_surface`).
    method : one of `RECONSTRUCTIONS`.
    fills_volume : whether `sample` fills the shape's volume or lies on its surface.
    eps : relative ridge of A (see `energy_matrix`).
    cache_dir : where fTetWild's meshes are cached by content hash (None: not kept).
    """
    V, F = reconstruct_surface(sample, method, fills_volume=fills_volume)
    return surface_tets(points, V, F, method, eps, cache_dir)


def surface_tets(points: np.ndarray, V: np.ndarray, F: np.ndarray, method: str,
                 eps: float = 1e-8, cache_dir: Path | None = None,
                 params: TetParams = TETWILD) -> TetReconstruction:
    """Tetrahedralize a given surface (V, F) with fTetWild `params` and locate `points` in it:
    the second half of `reconstruct_tets`, for surfaces made elsewhere (an image
    reconstruction's marching cubes, a ground-truth mesh). `method` names the surface in
    failures."""
    points = as_points(points)
    tet_V, tet_T, L, mass = _tetrahedralize(method, V, F, cache_dir, params)
    if not np.all(mass > 0):
        raise BaselineFailure(method, "the tet mesh has non-positive masses")
    tet_ids, bary = tet_interpolation(points, tet_V, tet_T)
    return TetReconstruction(method, points, tet_V, tet_T, energy_matrix(L, 1.0 / mass, eps),
                             piece_labels(len(tet_V), tet_T), tet_ids, bary)


def tet_interpolation(points: np.ndarray, tet_V: np.ndarray,
                      tet_T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Containing tet and barycentric coordinates of each point.

    Among the tets with the nearest centroids, the one whose smallest barycentric coordinate is
    largest is taken (it contains the point when that coordinate is >= 0); for points outside the
    mesh the coordinates are clipped at zero and renormalized.

    Returns
    -------
    tet_ids : [n]; barycentric : [n, 4], non-negative, rows summing to 1.
    """
    corners = tet_V[tet_T]
    count = min(_TET_CANDIDATES, len(tet_T))
    _, candidates = cKDTree(corners.mean(axis=1)).query(points, count)
    candidates = candidates.reshape(len(points), count)
    local = corners[candidates]
    edges = np.transpose(local[:, :, 1:] - local[:, :, :1], (0, 1, 3, 2))
    offsets = points[:, None, :] - local[:, :, 0]
    det = np.linalg.det(edges)
    safe = np.abs(det) > 1e-30
    coords = np.zeros(offsets.shape)
    coords[safe] = np.linalg.solve(edges[safe], offsets[safe][..., None])[..., 0]
    full = np.concatenate([1 - coords.sum(axis=2, keepdims=True), coords], axis=2)
    score = np.where(safe, full.min(axis=2), -np.inf)
    best = score.argmax(axis=1)
    rows = np.arange(len(points))
    barycentric = np.clip(full[rows, best], 0.0, None)
    return candidates[rows, best], barycentric / barycentric.sum(axis=1, keepdims=True)


def _tetrahedralize(method: str, V: np.ndarray, F: np.ndarray, cache_dir: Path | None,
                    params: TetParams) -> tuple[np.ndarray, np.ndarray, sp.csr_matrix,
                                                np.ndarray]:
    """fTetWild tet mesh of a (possibly open) surface and its libigl L and masses, through the
    isolated child process of `datagen.geometry` (cached in `cache_dir` when one is given)."""
    with tempfile.TemporaryDirectory(prefix="baseline-tets-") as scratch:
        try:
            tet, ops = tet_operators(V, F, params, Path(cache_dir or scratch),
                                     timeout=TETWILD_TIMEOUT)
        except InputError as err:
            raise BaselineFailure(method, err.message) from err
    return tet.vertices, tet.tets.astype(np.int64), ops.L, ops.mass
