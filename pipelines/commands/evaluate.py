"""`popout evaluate`, `popout calibrate` and `popout ablation`: the paper's deformation
benchmark, the choice of a checkpoint's inference settings, and the ablation table."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pipelines.carving.method import carving_method
from pipelines.command_flags import add_run_options, solver_settings
from pipelines.commands.inputs import require_file
from pipelines.errors import CommandError
from pipelines.evaluation.cache import WeightCache
from pipelines.evaluation.calibration import (
    DEFAULT_FLOORS,
    DEFAULT_ROTATIONS,
    DEFAULT_THRESHOLDS,
    calibrate,
)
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
from pipelines.evaluation.protocol import EvalConfig, evaluate
from pipelines.evaluation.tables import (
    group_methods,
    markdown_table,
    write_ablation,
    write_tables,
)
from pipelines.inference.assemble import RULES
from pipelines.inference.predict import store_inference_settings
from schemas.conventions import SPLITS
from schemas.engines import add_engine_options, engine_from_args

LEARNED = "learned"
CARVING = "learned_carving"
GROUND_TRUTH = "ground_truth"


def _methods(args: argparse.Namespace, settings: SolverSettings) -> dict[str, WeightMethod]:
    """The methods to compare: by default the learned one (with a checkpoint) and every
    baseline; then the opt-in oracle-surface reconstructions and attribution rows."""
    names, checkpoint = args.methods, args.checkpoint
    known = [LEARNED, CARVING, GROUND_TRUTH, *BASELINES]
    if names is None:
        names = (([LEARNED] if checkpoint else []) + ([CARVING] if args.carving else [])
                 + list(BASELINES))
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {known}")
    if (LEARNED in names or args.attribution) and checkpoint is None:
        raise ValueError("method 'learned' and --attribution need --checkpoint")
    if CARVING in names and args.carving is None:
        raise ValueError(f"method {CARVING!r} needs --carving")
    methods: dict[str, WeightMethod] = {}
    for name in names:
        if name == LEARNED:
            methods[name] = learned_method(require_file(checkpoint, "checkpoint"),
                                           args.device, settings)
        elif name == CARVING:
            methods[name] = carving_method(require_file(args.carving, "carving checkpoint"),
                                           settings)
        elif name == GROUND_TRUTH:
            methods[name] = ground_truth_method(settings)
        else:
            methods[name] = BASELINES[name](settings)
    if args.oracle_surface:
        methods.update({name: make(settings) for name, make in
                        ORACLE_SURFACE_BASELINES.items()
                        if name.split("@")[0] in names or args.methods is None})
    if args.attribution:
        methods.update(attribution_methods(require_file(checkpoint, "checkpoint"),
                                           args.device, settings))
    return methods


def _evaluate(args: argparse.Namespace) -> int:
    settings = solver_settings(args)
    config = EvalConfig(handle_counts=tuple(args.handles), deformations=args.deformations,
                        seed=args.seed, max_shapes=args.max_shapes, split=args.split,
                        families=tuple(args.families), displacement=args.displacement,
                        detail_shapes=args.figures, solver=settings)
    methods = _methods(args, settings)
    start = time.perf_counter()
    if args.retry_failures and args.cache is None:
        raise CommandError("--retry-failures needs --cache: it retries the failures kept there")
    cache = WeightCache(args.cache, args.retry_failures) if args.cache is not None else None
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


def add_evaluate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "evaluate",
        description="For each test shape: handles by seeded farthest point sampling, reference "
        "weights from the ground-truth tet Laplacian, target handle positions from other poses "
        "of the subject (random smooth displacements when there are none), then every method's "
        "weights on the same points and handles. Writes report.md (Table 1 and the metric "
        "definitions), table.csv, per_shape.csv, failures.csv and figures/ under --out.")
    parser.add_argument("--shards", type=Path, required=True, help="DATA/supervision folder")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="trained network (RUN/best.pt); without it only the baselines "
                        "are compared with the ground truth")
    parser.add_argument("--carving", type=Path, default=None,
                        help=f"trained carving classifier (`train carving`): adds method "
                        f"{CARVING}, the cotangent L of the points' Delaunay tets it keeps")
    parser.add_argument("--handles", type=int, nargs="+", default=[16, 32],
                        help="handle counts (default: 16 32)")
    parser.add_argument("--out", type=Path, required=True, help="report folder")
    parser.add_argument("--methods", nargs="+", default=None,
                        help=f"methods to compare: {LEARNED} (needs --checkpoint), "
                        f"{CARVING} (needs --carving), "
                        f"{GROUND_TRUTH} (a sanity row, zero error), or baselines "
                        f"{', '.join(BASELINES)}; default: {LEARNED} if a checkpoint is given, "
                        f"{CARVING} if --carving is, and every baseline")
    parser.add_argument("--oracle-surface", action="store_true",
                        help="also run the reconstruction baselines on the exact input "
                        "surface's vertices (an oracle setting, reported in its own table)")
    parser.add_argument("--attribution", action="store_true",
                        help="also report where the learned method's error comes from: "
                        "ground-truth labels through the inference code, learned L with the "
                        "true M^-1, true L with the learned M^-1 (needs --checkpoint)")
    parser.add_argument("--max-shapes", type=int, default=None,
                        help="evaluate only N shapes, spread evenly over the split")
    parser.add_argument("--families", nargs="+", default=[], metavar="NAME",
                        help="evaluate only shapes of these shape families (shards supervised "
                        "with --split-by family); default: every shape")
    parser.add_argument("--cache", type=Path, default=None,
                        help="folder where the baselines keep their weights per shape, so a "
                        "rerun (another checkpoint, more rows) recomputes only the network's; "
                        "a baseline's failure on a shape is kept there too")
    parser.add_argument("--retry-failures", action="store_true",
                        help="run the baselines again on the shapes where the cache holds "
                        "their failure (a fTetWild timeout on a busy machine)")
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
    checkpoint = require_file(args.checkpoint, "checkpoint")
    chosen, rows = calibrate(args.shards, checkpoint, config, args.rule, tuple(args.thresholds),
                             args.device, progress=not args.quiet, floors=tuple(args.floors),
                             rotations=tuple(args.rotations))
    store_inference_settings(checkpoint, chosen, rows)
    for row in rows:
        print(f"rotations {row['rotations']}, threshold {row['threshold']:g}, forest floor "
              f"{row['forest_floor']:g}: Weight L1 {row['weight_l1']:.4g} on {row['shapes']} "
              f"shapes, {row['failures']} failures")
    print(f"stored in {checkpoint}: rule {chosen.rule}, edge threshold "
          f"{chosen.edge_threshold:g}, forest floor {chosen.forest_floor:g}, rotations "
          f"{chosen.rotations}")
    return 0


def add_calibrate(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "calibrate",
        description="Evaluate the learned method with each edge-weight threshold (forest "
        "floor and rotation count) on the validation split (the benchmark's protocol, Weight "
        "L1 against the ground-truth weights), and store the best in the checkpoint: evaluate "
        "and deform then use it.")
    parser.add_argument("--shards", type=Path, nargs="+", required=True,
                        help="DATA/supervision folder(s): the validation rows of all of them "
                        "(a network trained on a mix is calibrated on the mix)")
    parser.add_argument("--checkpoint", type=Path, required=True,
                        help="trained network (RUN/best.pt); rewritten with the settings")
    parser.add_argument("--split", default="val", choices=[s for s in SPLITS if s != "test"],
                        help="split to choose on (default val; never test)")
    parser.add_argument("--thresholds", type=float, nargs="+", default=list(DEFAULT_THRESHOLDS),
                        help="edge-weight thresholds to try (0: keep every pair)")
    parser.add_argument("--floors", type=float, nargs="+", default=list(DEFAULT_FLOORS),
                        help="forest floors to try with each threshold: on a maximum spanning "
                        "forest by edge weight, pairs with a smaller weight take L = floor * "
                        "phi, so that no point loses all its pairs (0: L as predicted; "
                        "default: 0 and 1)")
    parser.add_argument("--rotations", type=int, nargs="+", default=list(DEFAULT_ROTATIONS),
                        help="rotation counts to try: the prediction is the mean over this "
                        "many evenly spaced turns of the points about the up axis (default 1)")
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
        label: learned_method(require_file(path, "checkpoint"), args.device, settings)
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


def add_ablation(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "ablation",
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


