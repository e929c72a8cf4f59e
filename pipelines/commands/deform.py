"""`popout deform`: a point cloud deformed with the learned bounded biharmonic weights, from
the Laplacian network's prediction or the Delaunay tets the carving classifier keeps."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh
from scipy import sparse

from pipelines.carving.classifier import load_carving
from pipelines.carving.laplacian import carved_laplacian
from pipelines.command_flags import add_run_options, solver_settings
from pipelines.commands.inputs import require_file
from pipelines.deform.bbw import bbw_weights
from pipelines.deform.blend import deform_affine, deform_points
from pipelines.deform.handle_files import read_handles, read_targets
from pipelines.inference.assemble import energy_matrix
from pipelines.inference.predict import inference_settings, learned_energy, load_model
from schemas.conventions import to_unit_sphere


def _read_points(path: Path) -> np.ndarray:
    """The vertices of a point cloud (or mesh) file."""
    require_file(path, "point cloud")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(f"cannot read {path} as a point cloud: {exc}") from exc
    points = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    if points.ndim != 2 or len(points) < 4:
        raise ValueError(f"{path} holds {len(points)} points; a point cloud needs at least 4")
    return points


def _energy(args: argparse.Namespace, unit_points: np.ndarray, eps: float) -> sparse.csr_array:
    """A of the points (normalized to the unit sphere) from --carving or --checkpoint."""
    if args.carving is not None:
        model = load_carving(require_file(args.carving, "carving checkpoint"))
        L, mass = carved_laplacian(unit_points, model)
        return energy_matrix(L, 1.0 / mass, eps)
    model, _ = load_model(require_file(args.checkpoint, "checkpoint"), args.device)
    return learned_energy(model, unit_points, inference_settings(args.checkpoint), eps)


def _deform(args: argparse.Namespace) -> int:
    points = _read_points(args.points)
    handles = read_handles(args.handles, points)
    targets = read_targets(args.targets, len(handles))
    if len(handles) >= len(points):
        raise ValueError(f"{len(handles)} handles but only {len(points)} points")
    settings = solver_settings(args)
    A = _energy(args, to_unit_sphere(points)[0], settings.eps)
    weights = bbw_weights(A, handles, settings.tol, settings.max_iter, settings.workers)
    if targets.ndim == 3:
        deformed = deform_affine(points, weights, targets)
    else:
        deformed = deform_points(points, weights, points[handles], targets)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    trimesh.PointCloud(deformed).export(args.out)
    if args.weights_out is not None:
        args.weights_out.parent.mkdir(parents=True, exist_ok=True)
        np.save(args.weights_out, weights)
    print(f"deformed {len(points)} points with {len(handles)} handles -> {args.out}")
    return 0


def add_deform(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "deform",
        description="Predict L and M^-1 for the points with the network, or take them from "
        "the Delaunay tets the carving classifier keeps (on the points normalized to the unit "
        "sphere), build A = L M^-1 L + eps I, solve bounded biharmonic "
        "weights for the handles, blend the handle transforms and write the deformed points.")
    parser.add_argument("--points", type=Path, required=True,
                        help="input point cloud (PLY, or any file trimesh reads; its vertices)")
    parser.add_argument("--handles", type=Path, required=True,
                        help="text file, one handle per line: a point index, or 'x y z' "
                        "snapped to the nearest point")
    parser.add_argument("--targets", type=Path, required=True,
                        help="text file, one line per handle in order: target position "
                        "'x y z', or 12 numbers of a row-major 3x4 affine transform [R | t]")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", type=Path, help="trained Laplacian network")
    source.add_argument("--carving", type=Path,
                        help="trained carving classifier (`train carving`, models/carving.pt) "
                        "instead of the network: the cotangent L of the points' Delaunay tets "
                        "it keeps; for clouds that fill a volume (tet vertices), as it was "
                        "trained on")
    parser.add_argument("--out", type=Path, required=True, help="deformed point cloud (PLY)")
    parser.add_argument("--weights-out", type=Path, default=None,
                        help="also save the weights [n, h] as .npy")
    add_run_options(parser, quiet=False)
    parser.set_defaults(func=_deform)


