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
    """One reconstructed image: the input, the surface and its framing camera."""

    image: np.ndarray
    mesh: trimesh.Trimesh
    camera: Camera


def side_camera(camera: Camera) -> Camera:
    """The framing camera turned 90 degrees about the up axis (seeing the object from its
    left), so the picture shows the reconstructed depth."""
    eye = np.array([camera.distance, 0.0, 0.0])
    return dataclasses.replace(camera, world_to_camera=look_at(eye, np.zeros(3),
                                                               np.array([0.0, 0.0, 1.0])))


def _points(axis: plt.Axes, example: Example, camera: Camera, samples: np.ndarray) -> None:
    pixels, depth = project(samples, camera)
    order = np.argsort(-depth)
    axis.imshow(np.zeros(example.image.shape[:2]), cmap="gray", vmin=0, vmax=1)
    axis.scatter(pixels[order, 0], pixels[order, 1], c=-depth[order], s=0.3, cmap="viridis",
                 linewidths=0)


def recon_figure(examples: list[Example], path: Path, seed: int = 0) -> None:
    """One row per example: the input, the surface seen from the input's camera and from the
    side (surface samples drawn with a generator seeded by `seed`, nearer = brighter)."""
    rng = np.random.default_rng(seed)
    fig, axes = plt.subplots(len(examples), 3, figsize=(7.5, 2.6 * len(examples)),
                             squeeze=False)
    for row, example in zip(axes, examples, strict=True):
        samples, _ = trimesh.sample.sample_surface(example.mesh, 20000, seed=rng)
        row[0].imshow(example.image[..., :3])
        _points(row[1], example, example.camera, samples)
        _points(row[2], example, side_camera(example.camera), samples)
        for axis, title in zip(row, ("input", "reconstruction", "side"), strict=True):
            axis.set_title(title, fontsize=9)
            axis.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
