"""A small ground-truth tet mesh (fTetWild on a trimesh capsule) and its libigl operators."""

from __future__ import annotations

import os
from pathlib import Path

import igl
import numpy as np
import pytetwild
import scipy.sparse as sp
import trimesh


def capsule_tets(scratch: Path, edge_length_fac: float = 0.07, height: float = 1.0,
                 radius: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Tet mesh of a capsule (about 600 vertices by default); pytetwild writes into
    `scratch`."""
    surface = trimesh.creation.capsule(height=height, radius=radius, count=[16, 16])
    here = os.getcwd()
    os.chdir(scratch)
    try:
        V, T = pytetwild.tetrahedralize(surface.vertices, surface.faces.astype(np.int32),
                                        edge_length_fac=edge_length_fac)
    finally:
        os.chdir(here)
    return np.asarray(V, dtype=np.float64), np.asarray(T, dtype=np.int64)


def biharmonic_energy(V: np.ndarray, T: np.ndarray) -> sp.csr_matrix:
    """libigl's BBW energy L M^-1 L (cotangent L, barycentric M, the tet default)."""
    L = igl.cotmatrix(V, T)
    M = igl.massmatrix(V, T, igl.MASSMATRIX_TYPE_BARYCENTRIC)
    return (L @ sp.diags(1.0 / M.diagonal()) @ L).tocsr()
