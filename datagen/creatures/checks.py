"""What makes a creature mesh usable: one closed, outward-facing solid, and how much of its
surface posing has pushed inside itself.

Skinning never changes the faces, so a posed mesh stays closed and manifold; what posing can
break is embedding: a limb pressed into the body, or the inside of a bent joint folding, leaves
surface inside the solid. `buried_fraction` measures that as the share of surface area whose
outside (a point just off each face along its normal) has a generalized winding number above
1/2, i.e. lies inside the shape (estimated on at most MAX_PROBES faces). fTetWild meshes the
union of such a surface; the metadata records the share so that a user can filter.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import trimesh

# Offset of the probe points, relative to the mesh's bounding-box diagonal, and at most how many
# faces are probed (every k-th face: an estimate of the share, deterministic).
PROBE_OFFSET = 1e-3
MAX_PROBES = 4000


@dataclass(frozen=True)
class SolidReport:
    """Checks of one mesh: closed and manifold, one body, volume (m^3), buried share."""

    watertight: bool
    bodies: int
    volume: float
    buried_fraction: float

    @property
    def ok(self) -> bool:
        """A single closed solid with positive volume."""
        return self.watertight and self.bodies == 1 and self.volume > 0


def buried_fraction(mesh: trimesh.Trimesh) -> float:
    """Share of the surface area whose outside lies inside the shape (see the module)."""
    offset = PROBE_OFFSET * float(np.linalg.norm(mesh.extents))
    chosen = slice(None, None, max(1, len(mesh.faces) // MAX_PROBES))
    probes = mesh.triangles_center[chosen] + offset * mesh.face_normals[chosen]
    winding = igl.fast_winding_number(np.asarray(mesh.vertices, dtype=np.float64),
                                      np.asarray(mesh.faces, dtype=np.int64), probes)
    area = mesh.area_faces[chosen]
    return float(area[winding > 0.5].sum() / area.sum())


def check_solid(vertices: np.ndarray, faces: np.ndarray) -> SolidReport:
    """The `SolidReport` of a surface (vertex order kept: nothing is merged or reordered)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return SolidReport(bool(mesh.is_watertight and mesh.is_winding_consistent),
                       int(mesh.body_count), float(mesh.volume), buried_fraction(mesh))
