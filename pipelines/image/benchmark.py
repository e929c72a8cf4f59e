"""The paper's Table 3 protocol on held-out renders, and the image-space check
(`popout image-benchmark`).

Each orthographic view of the split is reconstructed from its image and mask alone, exactly as
`popout reconstruct` does, and farthest-point handles are drawn on the reconstructed points.
The ground truth is the view's mesh tetrahedralized by fTetWild with libigl's cotangent L and
barycentric masses: BBW with each handle, carried into the mesh's frame by recon-eval's frame
transform (`to_view_frame`), at its nearest tet vertex, the weights carried to the
reconstructed points by barycentric interpolation in their tets (`ground_truth_weights`).
Each method's weights on the reconstructed points score Weight L1 x100 against them.

The image check moves the handles by seeded random smooth displacements. The truth is the
ground-truth mesh deformed by its ground-truth weights, drawn with the view's camera; ours is
the reconstruction deformed by a method's weights, drawn as `popout deform-image` draws it.
The truth is coloured from the input's pixel where the rest pose showed the point and from the
mesh's coloured surface samples where it was hidden; ours is drawn exactly as deform-image
draws it (the input's pixels on the front sheet, the reconstruction's colours where hidden).
Both are composited over the same inpainted background.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import trimesh
from tqdm import tqdm

from datagen.geometry import PRESETS, load_mesh
from datagen.geometry.cameras import Camera, project
from pipelines.data.index import spread
from pipelines.deform.bbw import BBWConvergenceError
from pipelines.deform.blend import random_smooth_displacements
from pipelines.deform.handles import farthest_point_handles
from pipelines.evaluation.baselines import BaselineFailure
from pipelines.evaluation.methods import SolverSettings, WeightSolver
from pipelines.evaluation.metrics import weight_l1
from pipelines.image.composite import composite
from pipelines.image.deformation import draw, prepare_scene
from pipelines.image.ground_truth import GROUND_TRUTH, ground_truth_weights, image_scores
from pipelines.image.image_io import Picture
from pipelines.image.raster import rasterize
from pipelines.image.render import HiddenColours, carry_weights, point_colours, render_deformed
from pipelines.reconstruction.crop import object_mask
from pipelines.reconstruction.data import camera_from_row, decode_png
from pipelines.reconstruction.evaluate import render_views, to_view_frame
from pipelines.reconstruction.reconstruct import Reconstruction, reconstruct
from pipelines.shipped_models import SHIPPED_TET_QUALITY

# Builds a method's solver (handle indices -> weights on the points) for a reconstruction.
SolverFactory = Callable[[Reconstruction], WeightSolver]
# The ground truth's fTetWild preset: `default`, the preset `datagen supervise` makes the
# Laplacian network's labels with, so the truth is the operator the network learned. It is
# tetrahedralized once per mesh (content-hash cache), and measured on a 2-core machine on a
# demo body (13k vertices) it took 24 s (2.7k tet vertices) against 18 s for `fast`: not too
# slow.
TRUTH_QUALITY = "default"
# Largest random handle displacement, a fraction of the handles' bounding-box diagonal (as the
# point-cloud benchmark's random deformations).
DISPLACEMENT = 0.1
# Errors that make a method's row a counted failure instead of ending the run.
FAILURES = (BaselineFailure, BBWConvergenceError, ValueError)
PER_VIEW_COLUMNS = ("sample_id", "mesh_id", "view", "method", "weight_l1", "points", "error")
IMAGE_COLUMNS = ("sample_id", "mesh_id", "view", "method", "mask_iou", "psnr", "ssim",
                 "error")


@dataclass(frozen=True)
class BenchmarkSettings:
    """Handles per view, the seed of handles and displacements, the reconstruction's grid and
    tet preset, the ground truth's tet preset and the BBW solver."""

    handles: int = 32
    seed: int = 0
    resolution: int = 128
    tet_quality: str = SHIPPED_TET_QUALITY
    truth_quality: str = TRUTH_QUALITY
    solver: SolverSettings = field(default_factory=SolverSettings)

    def __post_init__(self) -> None:
        if self.handles < 1:
            raise ValueError("--handles must be at least 1")
        for name, quality in (("tet", self.tet_quality), ("truth", self.truth_quality)):
            if quality not in PRESETS:
                raise ValueError(f"unknown {name} quality {quality!r}; choose one of "
                                 f"{sorted(PRESETS)}")


@dataclass(frozen=True)
class ViewFigure:
    """What the Figure 1 panels of one view show: the input, handle and target pixels, the
    deformed images of each method (None where it failed) and the truth's."""

    image: np.ndarray
    handles: np.ndarray
    targets: np.ndarray
    deformed: dict[str, np.ndarray | None]
    truth: np.ndarray | None


@dataclass(frozen=True)
class ViewScores:
    """One view's Weight L1 rows (PER_VIEW_COLUMNS), image-check rows (IMAGE_COLUMNS) and
    figure panels."""

    weight_rows: list[dict[str, Any]]
    image_rows: list[dict[str, Any]]
    figure: ViewFigure


@dataclass(frozen=True)
class TruthScene:
    """The ground truth of one view: its mesh, the view's camera (mesh frame), the map of
    reconstruction-frame points to the mesh frame and the colours of hidden mesh points."""

    mesh: trimesh.Trimesh
    camera: Camera
    to_mesh: Callable[[np.ndarray], np.ndarray]
    hidden_colours: HiddenColours


def _drawn(picture: Picture, background: np.ndarray, rest: np.ndarray, moved: np.ndarray,
           faces: np.ndarray, camera: Camera, hidden: HiddenColours) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """RGB and mask of a mesh moved from `rest` to `moved`, drawn as deform-image draws it."""
    render = render_deformed(rest, moved, faces, camera, picture.rgb, picture.mask,
                             rasterize(rest, faces, camera), hidden)
    return composite(background, render), render.mask


def score_view(picture: Picture, recon: Reconstruction, truth: TruthScene,
               solvers: dict[str, SolverFactory], settings: BenchmarkSettings,
               cache_dir: Path | None = None) -> ViewScores:
    """Weight L1 x100 of every method against the ground truth on the reconstructed points,
    and the image check, for one view; a method that fails gets a row with its error."""
    points = recon.points
    handles = farthest_point_handles(points, min(settings.handles, len(points)), settings.seed)
    displacements = random_smooth_displacements(points[handles], settings.seed, DISPLACEMENT)
    handle_mesh = truth.to_mesh(points[handles])
    moved_mesh = truth.to_mesh(points[handles] + displacements) - handle_mesh
    vertices = np.asarray(truth.mesh.vertices, dtype=np.float64)
    faces = np.asarray(truth.mesh.faces, dtype=np.int64)
    scene = prepare_scene(picture, recon)
    background = scene.background
    handle_pixels = project(points[handles], recon.camera)[0]
    target_pixels = project(points[handles] + displacements, recon.camera)[0]
    try:
        both = ground_truth_weights(truth.mesh, handle_mesh,
                                    np.vstack([truth.to_mesh(points), vertices]),
                                    settings.solver, cache_dir,
                                    PRESETS[settings.truth_quality])
    except FAILURES as exc:
        error = f"{GROUND_TRUTH}: {_message(exc)}"
        return ViewScores([_row(name, len(points), error=error) for name in solvers],
                          [_image_row(name, error=error) for name in solvers],
                          ViewFigure(picture.rgb, handle_pixels, target_pixels,
                                     dict.fromkeys(solvers), None))
    truth_weights, vertex_weights = both[:len(points)], both[len(points):]
    true_rgb, true_mask = _drawn(picture, background, vertices,
                                 vertices + vertex_weights @ moved_mesh, faces, truth.camera,
                                 truth.hidden_colours)
    weight_rows, image_rows = [], []
    deformed: dict[str, np.ndarray | None] = {}
    for name, solver in solvers.items():
        try:
            weights = solver(recon)(handles)
        except FAILURES as exc:
            weight_rows.append(_row(name, len(points), error=_message(exc)))
            image_rows.append(_image_row(name, error=_message(exc)))
            deformed[name] = None
            continue
        weight_rows.append(_row(name, len(points), weight_l1(truth_weights, weights)))
        render = draw(scene, carry_weights(points, weights, scene.sheet.vertices),
                      carry_weights(points, weights, scene.hidden.vertices), displacements)
        ours_rgb, ours_mask = composite(scene.background, render), render.mask
        deformed[name] = ours_rgb
        scores = image_scores(ours_rgb, ours_mask, true_rgb, true_mask)
        image_rows.append(_image_row(name, scores.mask_iou, scores.psnr, scores.ssim))
    return ViewScores(weight_rows, image_rows,
                      ViewFigure(picture.rgb, handle_pixels, target_pixels, deformed, true_rgb))


def _message(exc: Exception) -> str:
    """The first line of an error, for a CSV cell."""
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _row(method: str, points: int, l1: float = float("nan"), error: str = "") -> dict[str, Any]:
    return {"method": method, "weight_l1": l1, "points": points, "error": error}


def _image_row(method: str, iou: float = float("nan"), psnr: float = float("nan"),
               ssim: float = float("nan"), error: str = "") -> dict[str, Any]:
    return {"method": method, "mask_iou": iou, "psnr": psnr, "ssim": ssim, "error": error}


def run_benchmark(render_dir: Path, meshes_dir: Path, recon_model: torch.nn.Module,
                  solvers: dict[str, SolverFactory], settings: BenchmarkSettings, *,
                  split: str = "test", max_views: int | None = None, keep: int = 2,
                  progress: bool = True) -> tuple[list[dict[str, Any]], list[dict[str, Any]],
                                                  list[ViewFigure]]:
    """Weight L1 rows and image-check rows of every orthographic view of the split (at most
    `max_views`), and the figure panels of the first `keep` views. A view without a
    reconstructed surface is a failure row of every method."""
    chosen = spread(list(render_views(render_dir, split, "orthographic")), max_views)
    if not chosen:
        raise ValueError(f"no orthographic {split} views in {render_dir}")
    weight_rows: list[dict[str, Any]] = []
    image_rows: list[dict[str, Any]] = []
    figures: list[ViewFigure] = []
    meshes: dict[str, trimesh.Trimesh] = {}
    size = recon_model.config.image_size
    with tempfile.TemporaryDirectory(prefix="image-benchmark-") as cache:
        for view, samples in tqdm(chosen, desc="image-benchmark", disable=not progress):
            key = {"sample_id": view["sample_id"], "mesh_id": view["mesh_id"],
                   "view": view["view"]}
            if view["source"] not in meshes:
                meshes[view["source"]] = _ground_truth_mesh(Path(meshes_dir), view["source"])
            image = np.dstack([decode_png(view["image_png"]), decode_png(view["mask_png"])])
            picture = Picture(image, object_mask(image[..., 3]))
            try:
                recon = reconstruct(image, None, recon_model, resolution=settings.resolution,
                                    tet_quality=settings.tet_quality)
            except ValueError as exc:
                error = f"reconstruction: {_message(exc)}"
                weight_rows += [{**key, **_row(name, 0, error=error)} for name in solvers]
                image_rows += [{**key, **_image_row(name, error=error)} for name in solvers]
                continue
            truth = TruthScene(
                meshes[view["source"]], camera_from_row(view),
                lambda p, view=view, recon=recon: to_view_frame(p, view, recon.camera,
                                                                recon.box, size),
                point_colours(np.asarray(samples["surface_points"]).reshape(-1, 3),
                              np.asarray(samples["surface_rgb"]).reshape(-1, 3)))
            scores = score_view(picture, recon, truth, solvers, settings, Path(cache))
            weight_rows += [{**key, **row} for row in scores.weight_rows]
            image_rows += [{**key, **row} for row in scores.image_rows]
            if len(figures) < keep:
                figures.append(scores.figure)
    return weight_rows, image_rows, figures


def _ground_truth_mesh(meshes_dir: Path, source: str) -> trimesh.Trimesh:
    path = meshes_dir / source
    if not path.is_file():
        raise ValueError(f"ground-truth mesh {path} does not exist (is --meshes the folder "
                         "`datagen render` read?)")
    return load_mesh(path)


def summary_rows(weight_rows: list[dict[str, Any]],
                 methods: list[str]) -> list[dict[str, Any]]:
    """Table 3: per method, the mean Weight L1 x100 over its scored views, the views scored
    and the failures."""
    table = []
    for name in methods:
        rows = [r for r in weight_rows if r["method"] == name]
        scored = np.array([r["weight_l1"] for r in rows if not r["error"]], dtype=float)
        table.append({"method": name,
                      "weight_l1": float(scored.mean()) if len(scored) else float("nan"),
                      "views": len(scored), "failures": len(rows) - len(scored)})
    return table
