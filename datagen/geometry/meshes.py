"""Reading surface meshes of any trimesh format and normalizing them to the unit sphere."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from datagen.geometry.errors import InputError
from schemas.conventions import to_unit_sphere

MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


def load_mesh(path: Path) -> trimesh.Trimesh:
    """Load one triangle mesh; a scene is flattened with its node transforms.

    Raises InputError for a file that cannot be read or holds no usable surface.
    """
    try:
        loaded = trimesh.load(path, process=False)
    except (OSError, PermissionError) as exc:
        raise InputError("read", f"cannot read file: {exc.strerror or exc}") from exc
    except Exception as exc:  # trimesh raises many types for malformed files
        raise InputError("load", f"not a readable mesh: {type(exc).__name__}: {exc}") from exc
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InputError("load", "scene holds no geometry")
        loaded = loaded.to_mesh()
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError("load", f"file holds a {type(loaded).__name__}, not a triangle mesh")
    return check_surface(loaded)


def check_surface(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Reject surfaces no tetrahedralizer can use: no faces, non-finite or degenerate."""
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise InputError("load", "mesh has no faces")
    if not np.isfinite(mesh.vertices).all():
        raise InputError("load", "mesh has non-finite (NaN or inf) vertex coordinates")
    if mesh.faces.max() >= len(mesh.vertices) or mesh.faces.min() < 0:
        raise InputError("load", "face indices point outside the vertex list")
    if not mesh.area > 0:
        raise InputError("load", "mesh has zero surface area (all faces degenerate)")
    return mesh


def normalize(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, np.ndarray, float]:
    """The mesh in the normalized frame (`schemas.conventions.unit_sphere`).

    Returns the normalized copy, the centre and the scale: original = normalized * scale + centre.
    """
    try:
        vertices, center, scale = to_unit_sphere(mesh.vertices)
    except ValueError as exc:
        raise InputError("normalize", "all vertices coincide") from exc
    return trimesh.Trimesh(vertices, mesh.faces, process=False), center, scale


def is_watertight(mesh: trimesh.Trimesh) -> bool:
    """Closed and manifold once vertices at one position are merged (STL files are soups)."""
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=True).is_watertight
