"""`popout reconstruct` and `popout recon-eval`: the reconstructor's command lines."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import trimesh

from pipelines.command_flags import add_model_options, add_reconstruction_options, add_render_inputs
from pipelines.reconstruction.evaluate import (
    PER_VIEW_COLUMNS,
    VIEW_METRICS,
    evaluate_views,
    method_name,
)
from pipelines.reconstruction.figures import recon_figure
from pipelines.reconstruction.images import read_image
from pipelines.reconstruction.inflation import InflatedSilhouette
from pipelines.reconstruction.reconstruct import load_reconstructor, reconstruct
from pipelines.reconstruction.true_layers import TrueLayers
from pipelines.shipped_models import require_model


def _rgba(colors: np.ndarray) -> np.ndarray:
    rgb = np.clip(np.rint(np.asarray(colors) * 255.0), 0, 255).astype(np.uint8)
    return np.column_stack([rgb, np.full(len(rgb), 255, dtype=np.uint8)])


def _reconstruct(args: argparse.Namespace) -> int:
    image = read_image(args.image)
    mask = read_image(args.mask, "L") if args.mask else None
    model = load_reconstructor(require_model(args.recon, "reconstructor"))
    result = reconstruct(image, mask, model, resolution=args.resolution,
                         tet_quality=args.tet_quality)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    trimesh.PointCloud(result.points, colors=_rgba(result.colors)).export(args.out)
    print(f"{len(result.points)} points -> {args.out}")
    if args.mesh_out:
        mesh = result.mesh.copy()
        mesh.visual.vertex_colors = _rgba(result.surface_colours(mesh.vertices))
        args.mesh_out.parent.mkdir(parents=True, exist_ok=True)
        mesh.export(args.mesh_out)
        print(f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces -> {args.mesh_out}")
    return 0


def _summary(method: str, rows: list[dict]) -> dict:
    """Means and medians of every metric over a method's scored views; the depth extent's
    largest absolute error too (the issue's "every view")."""
    scored = [r for r in rows if not r["error"]]
    summary: dict = {"method": method, "views": len(rows), "failed": len(rows) - len(scored)}
    for name in VIEW_METRICS:
        values = np.array([r[name] for r in scored], dtype=float)
        summary[f"{name}_mean"] = float(values.mean()) if len(values) else float("nan")
        summary[f"{name}_median"] = float(np.median(values)) if len(values) else float("nan")
    extents = np.abs([r["depth_extent"] for r in scored])
    summary["depth_extent_max_abs"] = float(extents.max()) if len(extents) else float("nan")
    return summary


def _recon_eval(args: argparse.Namespace) -> int:
    models = [load_reconstructor(require_model(args.recon, "reconstructor"))]
    if args.floor:
        models.append(InflatedSilhouette())
    if args.oracle:
        models.append(TrueLayers)
    rows, summaries = [], []
    for position, model in enumerate(models):
        scored, examples = evaluate_views(
            args.shards, args.meshes, model, split=args.split, views=args.views,
            max_elevation=args.max_elevation, resolution=args.resolution,
            max_views=args.max_views, seed=args.seed,
            keep=args.figure_views if position == 0 else 0, progress=not args.quiet)
        rows += scored
        summaries.append(_summary(method_name(model), scored))
        args.out.mkdir(parents=True, exist_ok=True)
        if examples:
            recon_figure(examples, args.out / "recon_views.png", seed=args.seed)
    for name, table in (("recon_per_view.csv", rows), ("recon_summary.csv", summaries)):
        with open(args.out / name, "w", newline="") as handle:
            writer = csv.DictWriter(handle, list(table[0]) if table else PER_VIEW_COLUMNS)
            writer.writeheader()
            writer.writerows(table)
    for summary in summaries:
        print(f"{summary['method']}: {summary['views']} {args.split} views "
              f"({summary['failed']} without a surface): "
              + ", ".join(f"{n} {summary[f'{n}_mean']:.4f}" for n in VIEW_METRICS)
              + f" (means; distances in the meshes' units) -> {args.out}")
    return 0


def add_reconstruct(commands: argparse._SubParsersAction) -> None:
    """Register `popout reconstruct`."""
    parser = commands.add_parser(
        "reconstruct", help="reconstruct the object of an image as a coloured point cloud",
        description="Crop the image to its object (the alpha channel, or --mask), predict its "
        "peeled depth layers (or PIFu's occupancy, for a PIFu checkpoint), extract the surface "
        "with marching cubes, fill it with fTetWild and write the tet vertices (the Laplacian "
        "network's input distribution) with the reconstruction's colours as a PLY. "
        "Coordinates are the framing camera's world frame: x right, y away from the viewer, z "
        "up, one unit = half the crop's side.")
    parser.add_argument("image", type=Path, help="RGBA image, or RGB with --mask")
    parser.add_argument("--out", type=Path, required=True, help="coloured point cloud (PLY)")
    parser.add_argument("--mesh-out", type=Path, help="also write the coloured surface (PLY)")
    parser.add_argument("--mask", type=Path, help="object mask image (white = object); "
                        "overrides the alpha channel")
    add_model_options(parser, laplacian=False)
    add_reconstruction_options(parser)
    parser.set_defaults(func=_reconstruct)


def add_recon_eval(commands: argparse._SubParsersAction) -> None:
    """Register `popout recon-eval`."""
    parser = commands.add_parser(
        "recon-eval", help="reconstruction quality on held-out renders",
        description="Reconstruct every view of a split of `datagen render` shards from its "
        "image and mask alone and score it against the ground-truth mesh: Chamfer and "
        "point-to-surface distance (meshes' units), occupancy IoU at the mesh's labelled "
        "query points and the depth extent's relative error along the view's axis. Writes "
        "recon_per_view.csv, recon_summary.csv (a row per method) and recon_views.png into "
        "--out.")
    add_render_inputs(parser)
    add_model_options(parser, laplacian=False)
    parser.add_argument("--views", choices=("orthographic", "all"), default="orthographic",
                        help="views to score (default: orthographic)")
    parser.add_argument("--max-elevation", type=float, default=90.0, metavar="DEG",
                        help="score only cameras within DEG degrees of the horizon "
                        "(default: 90, every view)")
    add_reconstruction_options(parser, tets=False)
    parser.add_argument("--seed", type=int, default=0, help="seed of the surface samples")
    parser.add_argument("--figure-views", type=int, default=4,
                        help="views drawn in recon_views.png (input, reconstruction from the "
                        "input's camera and from the side; 0: no figure; default: 4)")
    parser.add_argument("--floor", action="store_true",
                        help="also score the no-learning floor (the silhouette inflated by its "
                        "distance transform) as its own rows")
    parser.add_argument("--oracle", action="store_true",
                        help="also score each view's own peeled layers meshed as predicted "
                        "ones are (the representation's ceiling; needs the render's layers)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=_recon_eval)

