"""Reconstruction quality on held-out renders (`popout recon-eval`).

Each view of the split is reconstructed from its image and mask alone, exactly as a user image
is. The reconstruction lives in its framing camera's world frame; it is carried into the mesh's
frame through the crop frame both cameras share: the view's own camera for x and y, and for
depth the convention training used (the frame's z = 0 plane at the camera's `distance` from
the object's centre). It is then scored against the ground-truth mesh and the view's
labelled query points (`pipelines.reconstruction.metrics`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from tqdm import tqdm

from datagen.geometry.cameras import Camera, to_camera
from datagen.geometry.meshes import load_mesh
from pipelines.data.index import open_shard, spread
from pipelines.reconstruction.crop import CropBox, crop_camera, from_ndc, to_ndc
from pipelines.reconstruction.data import (
    SAMPLE_COLUMNS,
    VIEW_COLUMNS,
    camera_from_row,
    decode_png,
    index_views,
)
from pipelines.reconstruction.figures import Example
from pipelines.reconstruction.inflation import InflatedSilhouette
from pipelines.reconstruction.layer_targets import LAYER_COLUMNS
from pipelines.reconstruction.layered_model import LayeredModel
from pipelines.reconstruction.metrics import METRICS, reconstruction_metrics
from pipelines.reconstruction.reconstruct import Reconstructor, reconstruct_surface
from pipelines.reconstruction.true_layers import TrueLayers

# Names of the reconstructors in the rows (`method`).
FLOOR = "inflated_silhouette"
ORACLE = "true_layers"


def method_name(model: Reconstructor | type[TrueLayers]) -> str:
    """The row name of a reconstructor: layers, pifu, the floor or the true layers."""
    if model is TrueLayers or isinstance(model, TrueLayers):
        return ORACLE
    if isinstance(model, InflatedSilhouette):
        return FLOOR
    return "layers" if isinstance(model, LayeredModel) else "pifu"

PER_VIEW_COLUMNS = ("method", "sample_id", "mesh_id", "view", "elevation_deg", "chamfer", "p2s",
                    "iou", "depth_extent", "chamfer_depth_aligned", "radius", "error")
# Scored per view besides METRICS: the reconstruction's extent along the view's axis over the
# truth's, less 1 (0: the right depth; a silhouette extruded through the cube scores high);
# and the Chamfer distance after moving the reconstruction along the view's axis so that its
# mean depth is the truth's (an oracle of the one thing a single orthographic image cannot
# tell: how far the object's centre lies behind its visible surface).
VIEW_METRICS = (*METRICS, "depth_extent", "chamfer_depth_aligned")


def depth_aligned(predicted: trimesh.Trimesh, truth: trimesh.Trimesh,
                  camera: Camera) -> trimesh.Trimesh:
    """The reconstruction moved along the camera axis so that its area-weighted mean depth is
    the truth's."""
    axis = camera.rotation[2]
    shift = (truth.triangles_center.T @ truth.area_faces / truth.area
             - predicted.triangles_center.T @ predicted.area_faces / predicted.area) @ axis
    return trimesh.Trimesh(np.asarray(predicted.vertices) + shift * axis, predicted.faces,
                           process=False)


def depth_extent(predicted: trimesh.Trimesh, truth: trimesh.Trimesh, camera: Camera) -> float:
    """Relative error of the reconstruction's depth extent along the camera axis."""
    ours, theirs = (np.ptp(to_camera(np.asarray(m.vertices), camera)[:, 2])
                    for m in (predicted, truth))
    return float(ours / theirs - 1.0)


def render_views(render_dir: Path, split: str, views: str, max_elevation: float = 90.0,
                 columns: Sequence[str] = ()) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    """(view row, samples row) of every chosen view ("orthographic" or "all", cameras within
    `max_elevation` degrees of the horizon) of a split, in shard order; the view rows hold
    the input's columns and the extra `columns`."""
    index = index_views(render_dir, split, views, max_elevation=max_elevation)
    for group in index.groups:
        rows = open_shard(group.path).read_row_group(
            group.index, columns=[*VIEW_COLUMNS, "mesh_id", "source", "view", *columns]
        ).to_pylist()
        for r in group.rows:
            path, sample_group, sample_row = index.samples[rows[r]["source_sha256"]]
            samples = open_shard(path).read_row_group(
                sample_group, columns=SAMPLE_COLUMNS).slice(sample_row, 1)
            yield rows[r], samples.to_pylist()[0]


def to_view_frame(points: np.ndarray, view: dict[str, Any], framing: Camera, box: CropBox,
                  size: int) -> np.ndarray:
    """Points (n, 3) carried from a reconstruction's framing camera's world frame (crop `box`
    resized to `size`) to the render's (the mesh's)."""
    ndc = to_ndc(points, crop_camera(framing, box, size), framing.distance)
    camera = camera_from_row(view)
    return from_ndc(ndc, crop_camera(camera, box, size), camera.distance)


def to_framing_frame(points: np.ndarray, view: dict[str, Any], framing: Camera, box: CropBox,
                     size: int) -> np.ndarray:
    """The inverse of `to_view_frame`: points (n, 3) of the render's frame in the framing
    camera's."""
    camera = camera_from_row(view)
    ndc = to_ndc(np.asarray(points, dtype=np.float64), crop_camera(camera, box, size),
                 camera.distance)
    return from_ndc(ndc, crop_camera(framing, box, size), framing.distance)


def in_view_frame(mesh: trimesh.Trimesh, view: dict[str, Any], framing: Camera, box: CropBox,
                  size: int) -> trimesh.Trimesh:
    """A reconstruction carried from its framing camera's world frame to the render's."""
    return trimesh.Trimesh(to_view_frame(mesh.vertices, view, framing, box, size), mesh.faces,
                           process=False)


def evaluate_views(render_dir: Path, meshes_dir: Path,
                   model: Reconstructor | type[TrueLayers], *,
                   split: str = "test", views: str = "orthographic",
                   max_elevation: float = 90.0, resolution: int = 128,
                   max_views: int | None = None, seed: int = 0, keep: int = 0,
                   progress: bool = True) -> tuple[list[dict[str, Any]], list[Example]]:
    """Per-view metrics rows (PER_VIEW_COLUMNS) of the split's views (at most `max_views`) and
    the first `keep` reconstructions (for `recon_figure`); surface samples are drawn from a
    generator seeded by `seed` and the view's position. A view without a reconstructed surface
    scores NaN and says why in `error`. `model` may be the class `TrueLayers` itself: every view
    is then reconstructed from its own stored layers (the representation's ceiling)."""
    rows, examples = [], []
    oracle = model is TrueLayers
    chosen = spread(list(render_views(render_dir, split, views, max_elevation,
                                      LAYER_COLUMNS if oracle else ())), max_views)
    if not chosen:
        raise ValueError(f"no {views} {split} views within {max_elevation} degrees of the "
                         f"horizon in {render_dir}")
    meshes: dict[str, trimesh.Trimesh] = {}
    for position, (view, samples) in enumerate(tqdm(chosen, desc="recon-eval",
                                                    disable=not progress)):
        source = view["source"]
        if source not in meshes:
            path = Path(meshes_dir) / source
            if not path.is_file():
                raise ValueError(f"ground-truth mesh {path} does not exist (is --meshes the "
                                 "folder `datagen render` read?)")
            meshes[source] = load_mesh(path)
        image = np.dstack([decode_png(view["image_png"]), decode_png(view["mask_png"])])
        reconstructor = TrueLayers(view) if oracle else model
        row = {"method": method_name(reconstructor), "sample_id": view["sample_id"],
               "mesh_id": view["mesh_id"], "view": view["view"],
               "elevation_deg": view["elevation_deg"], "radius": samples["radius"],
               "error": ""}
        try:
            surface = reconstruct_surface(image, None, reconstructor, resolution=resolution)
        except ValueError as exc:
            rows.append({**row, **dict.fromkeys(VIEW_METRICS, float("nan")), "error": str(exc)})
            continue
        if len(examples) < keep:
            truth = trimesh.Trimesh(to_framing_frame(meshes[source].vertices, view,
                                                     surface.camera, surface.box,
                                                     reconstructor.config.image_size),
                                    meshes[source].faces, process=False)
            examples.append(Example(image, surface.mesh, surface.camera, truth))
        placed = in_view_frame(surface.mesh, view, surface.camera, surface.box,
                               reconstructor.config.image_size)
        scores = reconstruction_metrics(
            placed, meshes[source], np.asarray(samples["query_points"]).reshape(-1, 3),
            np.asarray(samples["occupancy"]), np.random.default_rng([seed, position]))
        camera = camera_from_row(view)
        scores["depth_extent"] = depth_extent(placed, meshes[source], camera)
        aligned = reconstruction_metrics(
            depth_aligned(placed, meshes[source], camera), meshes[source],
            np.asarray(samples["query_points"]).reshape(-1, 3)[:1],
            np.asarray(samples["occupancy"])[:1], np.random.default_rng([seed, position]))
        scores["chamfer_depth_aligned"] = aligned["chamfer"]
        rows.append({**row, **scores})
    return rows, examples
