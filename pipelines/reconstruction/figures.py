"""A picture of reconstructions beside their inputs, to check them by eye (matplotlib, Agg)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen before pyplot loads)
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from datagen.geometry.cameras import Camera, look_at, project  # noqa: E402


@dataclass(frozen=True)
class Example:
    """One reconstructed image: the input, the surface and its framing camera, and the true
    surface in the same frame where it is known."""

    image: np.ndarray
    mesh: trimesh.Trimesh
    camera: Camera
    truth: trimesh.Trimesh | None = None


def side_camera(camera: Camera) -> Camera:
    """The framing camera turned 90 degrees about the up axis (seeing the object from its
    left), so the picture shows the reconstructed depth."""
    eye = np.array([camera.distance, 0.0, 0.0])
    return dataclasses.replace(camera, world_to_camera=look_at(eye, np.zeros(3),
                                                               np.array([0.0, 0.0, 1.0])))


def draw_points(axis: plt.Axes, shape: tuple[int, ...], camera: Camera,
                samples: np.ndarray) -> None:
    """Surface samples seen by `camera` on a black (H, W) panel, nearer = brighter."""
    pixels, depth = project(samples, camera)
    order = np.argsort(-depth)
    axis.imshow(np.zeros(shape[:2]), cmap="gray", vmin=0, vmax=1)
    axis.scatter(pixels[order, 0], pixels[order, 1], c=-depth[order], s=0.3, cmap="viridis",
                 linewidths=0)


def recon_figure(examples: list[Example], path: Path, seed: int = 0) -> None:
    """One row per example: the input, the surface seen from the input's camera and from the
    side, and the true surface from the same side where known (surface samples drawn with a
    generator seeded by `seed`, nearer = brighter)."""
    rng = np.random.default_rng(seed)
    columns = 4 if any(e.truth is not None for e in examples) else 3
    fig, axes = plt.subplots(len(examples), columns, figsize=(2.5 * columns,
                                                              2.6 * len(examples)),
                             squeeze=False)
    titles = ("input", "reconstruction", "side", "truth, side")
    for row, example in zip(axes, examples, strict=True):
        samples, _ = trimesh.sample.sample_surface(example.mesh, 20000, seed=rng)
        row[0].imshow(example.image[..., :3])
        draw_points(row[1], example.image.shape, example.camera, samples)
        draw_points(row[2], example.image.shape, side_camera(example.camera), samples)
        if example.truth is not None:
            truth, _ = trimesh.sample.sample_surface(example.truth, 20000, seed=rng)
            draw_points(row[3], example.image.shape, side_camera(example.camera), truth)
        for axis, title in zip(row, titles, strict=False):
            axis.set_title(title, fontsize=9)
            axis.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
