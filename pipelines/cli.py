"""The `popout` command line: the deformation benchmark and the deformation of a point cloud."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from datagen.jobs.options import add_engine_options, engine_from_args
from pipelines.deform.bbw import BBWConvergenceError, bbw_weights
from pipelines.deform.blend import deform_affine, deform_points
from pipelines.deform.handle_files import read_handles, read_targets
from pipelines.evaluation.cache import WeightCache
from pipelines.evaluation.calibration import DEFAULT_THRESHOLDS, calibrate
from pipelines.evaluation.figures import write_figures
from pipelines.evaluation.methods import (
    BASELINES,
    MAIN,
    ORACLE_SURFACE_BASELINES,
    SolverSettings,
    WeightMethod,
    attribution_methods,
    ground_truth_method,
    learned_method,
)
from pipelines.evaluation.protocol import EvalConfig, LostShapeError, evaluate
from pipelines.evaluation.tables import (
    group_methods,
    markdown_table,
    write_ablation,
    write_tables,
)
from pipelines.image.cli import add_deform_image, add_image_benchmark
from pipelines.image.edit.cli import add_edit
from pipelines.inference.assemble import RULES
from pipelines.inference.predict import (
    inference_settings,
    learned_energy,
    load_model,
    store_inference_settings,
)
from pipelines.options import add_run_options, solver_settings
from pipelines.reconstruction.cli import add_reconstruction_parsers
from schemas.conventions import SPLITS, to_unit_sphere

LEARNED = "learned"
GROUND_TRUTH = "ground_truth"


def _require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} does not exist")
    return path


def _methods(args: argparse.Namespace, settings: SolverSettings) -> dict[str, WeightMethod]:
    """The methods to compare: by default the learned one (with a checkpoint) and every
    baseline; then the opt-in oracle-surface reconstructions and attribution rows."""
    names, checkpoint = args.methods, args.checkpoint
    known = [LEARNED, GROUND_TRUTH, *BASELINES]
    if names is None:
        names = ([LEARNED] if checkpoint else []) + list(BASELINES)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {known}")
    if (LEARNED in names or args.attribution) and checkpoint is None:
        raise ValueError("method 'learned' and --attribution need --checkpoint")
    methods: dict[str, WeightMethod] = {}
    for name in names:
        if name == LEARNED:
            methods[name] = learned_method(_require_file(checkpoint, "checkpoint"),
                                           args.device, settings)
        elif name == GROUND_TRUTH:
            methods[name] = ground_truth_method(settings)
        else:
            methods[name] = BASELINES[name](settings)
    if args.oracle_surface:
        methods.update({name: make(settings) for name, make in
                        ORACLE_SURFACE_BASELINES.items()
                        if name.split("@")[0] in names or args.methods is None})
    if args.attribution:
        methods.update(attribution_methods(_require_file(checkpoint, "checkpoint"),
                                           args.device, settings))
    return methods


def _evaluate(args: argparse.Namespace) -> int:
    settings = solver_settings(args)
    config = EvalConfig(handle_counts=tuple(args.handles), deformations=args.deformations,
                        seed=args.seed, max_shapes=args.max_shapes, split=args.split,
                        displacement=args.displacement, detail_shapes=args.figures,
                        solver=settings)
    methods = _methods(args, settings)
    start = time.perf_counter()
    cache = WeightCache(args.cache) if args.cache is not None else None
    with engine_from_args(args) as engine:
        result = evaluate(args.shards, methods, config, progress=not args.quiet, cache=cache,
                          engine=engine)
    seconds = time.perf_counter() - start
    paths = write_tables(result, args.out)
    figures = write_figures(result, args.out / "figures")
    print(markdown_table(result, group_methods(result, MAIN)))
    print(f"{len(result.shapes)} shapes, {len(methods)} methods in {seconds:.1f} s; "
          f"{len(result.failures)} failures; report: {paths['report.md']} "
          f"({len(figures)} figures in {args.out / 'figures'})")
    return 0


def _read_points(path: Path) -> np.ndarray:
    """The vertices of a point cloud (or mesh) file."""
    _require_file(path, "point cloud")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(f"cannot read {path} as a point cloud: {exc}") from exc
    points = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    if points.ndim != 2 or len(points) < 4:
        raise ValueError(f"{path} holds {len(points)} points; a point cloud needs at least 4")
    return points


def _deform(args: argparse.Namespace) -> int:
    points = _read_points(args.points)
    handles = read_handles(args.handles, points)
    targets = read_targets(args.targets, len(handles))
    if len(handles) >= len(points):
        raise ValueError(f"{len(handles)} handles but only {len(points)} points")
    model, _ = load_model(_require_file(args.checkpoint, "checkpoint"), args.device)
    settings = solver_settings(args)
    A = learned_energy(model, to_unit_sphere(points)[0], inference_settings(args.checkpoint),
                       settings.eps)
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


def _add_evaluate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "evaluate", help="the paper's deformation benchmark on a shard folder's test split",
        description="For each test shape: handles by seeded farthest point sampling, reference "
        "weights from the ground-truth tet Laplacian, target handle positions from other poses "
        "of the subject (random smooth displacements when there are none), then every method's "
        "weights on the same points and handles. Writes report.md (Table 1 and the metric "
        "definitions), table.csv, per_shape.csv, failures.csv and figures/ under --out.")
    parser.add_argument("--shards", type=Path, required=True, help="DATA/supervision folder")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="trained network (RUN/best.pt); without it only the baselines "
                        "are compared with the ground truth")
    parser.add_argument("--handles", type=int, nargs="+", default=[16, 32],
                        help="handle counts (default: 16 32)")
    parser.add_argument("--out", type=Path, required=True, help="report folder")
    parser.add_argument("--methods", nargs="+", default=None,
                        help=f"methods to compare: {LEARNED} (needs --checkpoint), "
                        f"{GROUND_TRUTH} (a sanity row, zero error), or baselines "
                        f"{', '.join(BASELINES)}; default: {LEARNED} if a checkpoint is given, "
                        "and every baseline")
    parser.add_argument("--oracle-surface", action="store_true",
                        help="also run the reconstruction baselines on the exact input "
                        "surface's vertices (an oracle setting, reported in its own table)")
    parser.add_argument("--attribution", action="store_true",
                        help="also report where the learned method's error comes from: "
                        "ground-truth labels through the inference code, learned L with the "
                        "true M^-1, true L with the learned M^-1 (needs --checkpoint)")
    parser.add_argument("--max-shapes", type=int, default=None,
                        help="evaluate only N shapes, spread evenly over the split")
    parser.add_argument("--cache", type=Path, default=None,
                        help="folder where the baselines keep their weights per shape, so a "
                        "rerun (another checkpoint, more rows) recomputes only the network's")
    parser.add_argument("--deformations", type=int, default=4,
                        help="target deformations per shape (default 4)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the handles, pose choices and random displacements")
    parser.add_argument("--split", default="test", choices=SPLITS,
                        help="split to evaluate (default test)")
    parser.add_argument("--displacement", type=float, default=0.1,
                        help="largest random smooth handle displacement for shapes without "
                        "other poses, as a fraction of the handles' bounding-box diagonal "
                        "(default 0.1)")
    parser.add_argument("--figures", type=int, default=2,
                        help="shapes to draw weight and deformation pictures of (default 2)")
    add_run_options(parser)
    add_engine_options(parser)
    parser.set_defaults(func=_evaluate)


def _calibrate(args: argparse.Namespace) -> int:
    settings = solver_settings(args)
    config = EvalConfig(handle_counts=tuple(args.handles), deformations=1, seed=args.seed,
                        max_shapes=args.max_shapes, split=args.split, detail_shapes=0,
                        solver=settings)
    checkpoint = _require_file(args.checkpoint, "checkpoint")
    chosen, rows = calibrate(args.shards, checkpoint, config, args.rule, tuple(args.thresholds),
                             args.device, progress=not args.quiet)
    store_inference_settings(checkpoint, chosen, rows)
    for row in rows:
        print(f"threshold {row['threshold']:g}: Weight L1 {row['weight_l1']:.4g} on "
              f"{row['shapes']} shapes, {row['failures']} failures")
    print(f"stored in {checkpoint}: rule {chosen.rule}, edge threshold {chosen.edge_threshold:g}")
    return 0


def _add_calibrate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "calibrate", help="choose the inference settings of a checkpoint on the validation split",
        description="Evaluate the learned method with each edge-weight threshold on the "
        "validation split (the benchmark's protocol, Weight L1 against the ground-truth "
        "weights), and store the best in the checkpoint: evaluate and deform then use it.")
    parser.add_argument("--shards", type=Path, required=True, help="DATA/supervision folder")
    parser.add_argument("--checkpoint", type=Path, required=True,
                        help="trained network (RUN/best.pt); rewritten with the settings")
    parser.add_argument("--split", default="val", choices=[s for s in SPLITS if s != "test"],
                        help="split to choose on (default val; never test)")
    parser.add_argument("--thresholds", type=float, nargs="+", default=list(DEFAULT_THRESHOLDS),
                        help="edge-weight thresholds to try (0: keep every pair)")
    parser.add_argument("--rule", default="union", choices=RULES,
                        help="assembly rule (union: keep a pair either point lists; mutual: "
                        "only pairs both list, as the public code)")
    parser.add_argument("--handles", type=int, nargs="+", default=[16],
                        help="handle counts to average over (default 16)")
    parser.add_argument("--max-shapes", type=int, default=None,
                        help="use only N shapes, spread evenly over the split")
    parser.add_argument("--seed", type=int, default=0, help="seed of the handles")
    add_run_options(parser)
    parser.set_defaults(func=_calibrate)


def _checkpoint_label(text: str) -> tuple[str, Path]:
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"expected LABEL=CHECKPOINT, got {text!r}")
    return label, Path(path)


def _ablation(args: argparse.Namespace) -> int:
    settings = solver_settings(args)
    labels = [label for label, _ in args.checkpoint]
    if len(set(labels)) != len(labels):
        raise ValueError(f"each --checkpoint needs its own label, got {labels}")
    methods: dict[str, WeightMethod] = {
        label: learned_method(_require_file(path, "checkpoint"), args.device, settings)
        for label, path in args.checkpoint
    }
    config = EvalConfig(handle_counts=tuple(args.handles), deformations=args.deformations,
                        seed=args.seed, max_shapes=args.max_shapes, detail_shapes=0,
                        solver=settings)
    result = evaluate(args.shards, methods, config, progress=not args.quiet)
    path = write_ablation(result, args.out)
    print(markdown_table(result))
    print(f"{len(result.shapes)} shapes, {len(methods)} networks; table: {path}")
    return 0


def _add_ablation(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "ablation", help="the paper's Table 4: several trained variants under one protocol",
        description="Evaluate each labelled checkpoint (e.g. ours, no_kps, no_alpha, em_only, "
        "ad_only: networks trained with the matching `train` switches) as the learned method "
        "on the same test shapes and handles, and write ablation.csv and ablation.md.")
    parser.add_argument("--shards", type=Path, required=True, help="DATA/supervision folder")
    parser.add_argument("--checkpoint", type=_checkpoint_label, action="append", required=True,
                        metavar="LABEL=PATH", help="a variant's checkpoint, once per variant")
    parser.add_argument("--out", type=Path, required=True, help="folder for the table")
    parser.add_argument("--handles", type=int, nargs="+", default=[16, 32],
                        help="handle counts (default: 16 32)")
    parser.add_argument("--deformations", type=int, default=4,
                        help="target deformations per shape (default 4)")
    parser.add_argument("--max-shapes", type=int, default=None,
                        help="evaluate only N shapes, spread evenly over the test split")
    parser.add_argument("--seed", type=int, default=0, help="seed of handles and targets")
    add_run_options(parser)
    parser.set_defaults(func=_ablation)


def _add_deform(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "deform", help="deform a point cloud with learned bounded biharmonic weights",
        description="Predict L and M^-1 for the points with the network (on the points "
        "normalized to the unit sphere), build A = L M^-1 L + eps I, solve bounded biharmonic "
        "weights for the handles, blend the handle transforms and write the deformed points.")
    parser.add_argument("--points", type=Path, required=True,
                        help="input point cloud (PLY, or any file trimesh reads; its vertices)")
    parser.add_argument("--handles", type=Path, required=True,
                        help="text file, one handle per line: a point index, or 'x y z' "
                        "snapped to the nearest point")
    parser.add_argument("--targets", type=Path, required=True,
                        help="text file, one line per handle in order: target position "
                        "'x y z', or 12 numbers of a row-major 3x4 affine transform [R | t]")
    parser.add_argument("--checkpoint", type=Path, required=True, help="trained network")
    parser.add_argument("--out", type=Path, required=True, help="deformed point cloud (PLY)")
    parser.add_argument("--weights-out", type=Path, default=None,
                        help="also save the weights [n, h] as .npy")
    add_run_options(parser, quiet=False)
    parser.set_defaults(func=_deform)


def build_parser() -> argparse.ArgumentParser:
    """The `popout` parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="popout",
        description="Pop-Out Motion: learned shape Laplacians for 3D-aware deformation.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_evaluate(commands)
    _add_calibrate(commands)
    _add_ablation(commands)
    _add_deform(commands)
    add_reconstruction_parsers(commands)
    add_deform_image(commands)
    add_image_benchmark(commands)
    add_edit(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `popout` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError, BBWConvergenceError, LostShapeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
