"""The paper's Figure 1 for a benchmark view (the input, its handles with arrows to their
targets, our deformed image, the marching-cubes one and the truth), and deform-image's
picture of one run (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen before pyplot loads)
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from datagen.geometry.cameras import Camera  # noqa: E402
from pipelines.image.benchmark import ViewFigure  # noqa: E402
from pipelines.reconstruction.figures import draw_points, side_camera  # noqa: E402

# Panel titles of the methods, in the paper's words.
TITLES = {"learned": "ours (learned L)", "marching_cubes": "marching cubes"}


def view_figure(figure: ViewFigure, path: Path) -> None:
    """One row: input, handles and arrows, each method's deformed image, the truth (a blank
    panel where a method or the truth failed)."""
    panels: list[tuple[str, np.ndarray | None]] = [("input", figure.image),
                                                   ("handles", figure.image)]
    panels += [(TITLES.get(name, name), image) for name, image in figure.deformed.items()]
    panels.append(("ground truth", figure.truth))
    fig, axes = plt.subplots(1, len(panels), figsize=(2.4 * len(panels), 2.6), squeeze=False)
    for axis, (title, image) in zip(axes[0], panels, strict=True):
        if image is not None:
            axis.imshow(image)
        axis.set_title(title, fontsize=9)
        axis.axis("off")
    arrows = axes[0][1]
    offset = figure.targets - figure.handles
    arrows.scatter(figure.handles[:, 0], figure.handles[:, 1], s=8, c="red", linewidths=0)
    arrows.quiver(figure.handles[:, 0], figure.handles[:, 1], offset[:, 0], offset[:, 1],
                  color="yellow", angles="xy", scale_units="xy", scale=1.0, width=0.006)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_figure(image: np.ndarray, deformed: np.ndarray, handles: np.ndarray,
               targets: np.ndarray, mesh: trimesh.Trimesh, camera: Camera, path: Path,
               seed: int = 0) -> None:
    """One row: the input with its handles and arrows to their targets, the deformed image,
    and the reconstruction seen from the side (surface samples from a generator seeded by
    `seed`, nearer = brighter), which shows the depth the deformation used."""
    fig, axes = plt.subplots(1, 3, figsize=(7.5, 2.8), squeeze=False)
    left, middle, right = axes[0]
    left.imshow(image)
    offset = targets[:, :2] - handles
    left.scatter(handles[:, 0], handles[:, 1], s=10, c="red", linewidths=0)
    left.quiver(handles[:, 0], handles[:, 1], offset[:, 0], offset[:, 1], color="yellow",
                angles="xy", scale_units="xy", scale=1.0, width=0.006)
    middle.imshow(deformed)
    samples, _ = trimesh.sample.sample_surface(mesh, 20000, seed=np.random.default_rng(seed))
    draw_points(right, image.shape, side_camera(camera), samples)
    for axis, title in zip(axes[0], ("input and handles", "deformed",
                                     "reconstruction, side"), strict=True):
        axis.set_title(title, fontsize=9)
        axis.axis("off")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
