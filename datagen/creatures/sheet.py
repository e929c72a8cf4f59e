"""A contact sheet of a creatures folder: one row per family, one shaded picture per instance.

Drawn with matplotlib (no GPU, no OpenGL context): each mesh is projected orthographically
from a fixed three-quarter view and its faces are painted back to front with Lambert shading,
which is enough to check shapes, limbs and contacts at a glance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import trimesh

from schemas.storage import Storage

AZIMUTH = np.radians(-60.0)
ELEVATION = np.radians(20.0)
LIGHT = np.array([0.3, -0.8, 0.6])


def _view(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Screen x, y and nearness (larger is nearer) of vertices seen from the camera direction
    AZIMUTH / ELEVATION (Z up)."""
    ca, sa, ce, se = np.cos(AZIMUTH), np.sin(AZIMUTH), np.cos(ELEVATION), np.sin(ELEVATION)
    toward = np.array([ce * ca, ce * sa, se])
    right = np.array([-sa, ca, 0.0])
    up = np.cross(toward, right)
    return vertices @ np.column_stack([right, up]), vertices @ toward


def draw_mesh(axis: object, mesh: trimesh.Trimesh, colour: tuple[float, float, float]) -> None:
    """Paint `mesh` on a matplotlib axis, faces sorted far to near, Lambert-shaded."""
    from matplotlib.collections import PolyCollection

    screen, depth = _view(np.asarray(mesh.vertices))
    faces = np.asarray(mesh.faces)
    order = np.argsort(depth[faces].mean(axis=1))
    light = LIGHT / np.linalg.norm(LIGHT)
    shade = 0.25 + 0.75 * np.clip(mesh.face_normals[order] @ light, 0.0, 1.0)
    colours = np.clip(np.outer(shade, colour), 0.0, 1.0)
    axis.add_collection(PolyCollection(screen[faces[order]], facecolors=colours,
                                       edgecolors="none", antialiased=False))
    low, high = screen.min(axis=0), screen.max(axis=0)
    half = (high - low).max() / 2 * 1.05
    middle = (low + high) / 2
    axis.set_xlim(middle[0] - half, middle[0] + half)
    axis.set_ylim(middle[1] - half, middle[1] + half)


def contact_sheet(meshes: str | Path, out: Path, per_family: int = 4, pose: str = "pose-01",
                  tile: float = 1.6) -> int:
    """Draw `per_family` instances of every family under `meshes` (a creatures folder or URI)
    in pose `pose` (pose-00 where a run has no such pose) to the PNG `out`; returns the number
    of pictures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Storage(meshes)
    with folder.open("metadata.parquet") as handle:
        rows = pq.read_table(handle, columns=["file", "family", "subject", "pose",
                                              "pose_family"]).to_pylist()
    families = sorted({r["family"] for r in rows})
    if not any(r["pose"] == pose for r in rows):
        pose = "pose-00"
    figure, axes = plt.subplots(len(families), per_family, squeeze=False,
                                figsize=(tile * per_family, tile * len(families)))
    palette = plt.get_cmap("tab10")
    drawn = 0
    for row_index, family in enumerate(families):
        chosen = sorted((r for r in rows if r["family"] == family and r["pose"] == pose),
                        key=lambda r: r["subject"])[:per_family]
        for column, axis in enumerate(axes[row_index]):
            axis.set_axis_off()
            axis.set_aspect("equal")
            if column >= len(chosen):
                continue
            row = chosen[column]
            mesh = trimesh.load(trimesh.util.wrap_as_stream(folder.read_bytes(row["file"])),
                                file_type="ply", process=False)
            draw_mesh(axis, mesh, palette(row_index % 10)[:3])
            axis.set_title(f"{row['subject']} {row['pose_family']}", fontsize=6)
            drawn += 1
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=110)
    plt.close(figure)
    return drawn
