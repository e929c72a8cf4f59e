"""`datagen`: the data-generation command line (characters, supervise, inspect, render...)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from datagen.geometry.tetwild import PRESETS, TetParams
from datagen.jobs.engines import ENGINES, Engine
from datagen.jobs.options import add_engine_options, add_job_options, command_engine
from datagen.jobs.runner import RunSummary, run_stage
from datagen.render.cli import add_render_parsers
from schemas.storage import absolute, local_folder, location


def _characters(args: argparse.Namespace, engine: Engine | None = None) -> int:
    from datagen.characters.writer import write_characters

    with command_engine(args, engine) as runner:
        metadata = write_characters(args.out, args.subjects, args.poses, args.seed,
                                    topology=args.topology, progress=not args.quiet,
                                    engine=runner)
    print(f"wrote {args.subjects * args.poses} meshes to {args.out} (metadata: {metadata})")
    return 0


def _creatures(args: argparse.Namespace, engine: Engine | None = None) -> int:
    from datagen.creatures.writer import write_creatures

    with command_engine(args, engine) as runner:
        summary = write_creatures(args.out, args.family, args.per_family, args.poses,
                                  args.seed, progress=not args.quiet, engine=runner)
    for failure in summary.failures:
        print(f"FAILED {failure['source']} [{failure['step']}] {failure['error_class']}: "
              f"{failure['message']}", file=sys.stderr)
    print(f"wrote {summary.meshes} meshes of {summary.instances} instances to {args.out} "
          f"(metadata: {summary.metadata})")
    if args.sheet is not None:
        from datagen.creatures.sheet import contact_sheet

        count = contact_sheet(args.out, args.sheet)
        print(f"contact sheet of {count} instances: {args.sheet}")
    if summary.failures:
        print(f"{len(summary.failures)} instance(s) failed: see {args.out}/failures.parquet")
    return 1 if summary.failures else 0


def _tet_params(args: argparse.Namespace) -> TetParams:
    preset = PRESETS[args.quality]
    overrides = {
        name: getattr(args, name)
        for name in ("edge_length_fac", "epsilon", "stop_energy", "num_opt_iter")
        if getattr(args, name) is not None
    }
    return TetParams(**{**preset.__dict__, **overrides})


def _tet_threads(args: argparse.Namespace) -> int:
    """All cores for a single local worker; one thread each when workers share the cores."""
    if args.tet_threads is not None:
        return args.tet_threads
    return 0 if args.engine == "local" and args.workers <= 1 else 1


def _supervise(args: argparse.Namespace, engine: Engine | None = None) -> int:
    from datagen.jobs.sources import find_meshes
    from datagen.supervise.stage import supervision_stage

    items, input_failures = find_meshes(args.meshes, "supervision")
    if not items and not input_failures:
        print(f"error: no mesh files (obj, ply, stl, off, glb, gltf) under {args.meshes}",
              file=sys.stderr)
        return 2
    for failure in input_failures:
        print(f"FAILED {failure['source']} [{failure['step']}] {failure['message']}",
              file=sys.stderr)
    stage = supervision_stage(
        k=args.k,
        tet=_tet_params(args),
        seed=args.seed,
        split_by=args.split_by,
        split_fractions=tuple(args.split_fractions),
        batch_size=args.shard_size,
        cache_dir=local_folder(args.out, "cache", "tets"),
        timeout=args.timeout,
        threads=_tet_threads(args),
    )
    with command_engine(args, engine) as runner:
        summary = run_stage(stage, items, args.out, engine=runner, progress=not args.quiet,
                            input_failures=input_failures, retry_failed=args.retry_failed,
                            inputs_root=absolute(args.meshes))
    _print_summary(summary, args.out, "supervision")
    return 0 if summary.ok else 1


def _print_summary(summary: RunSummary, out: str | Path, kind: str) -> None:
    from datagen.jobs.report import dataset_summary

    print(f"\n{summary.units} units: {summary.computed} computed, {summary.skipped} already "
          f"committed, in {summary.seconds:.1f} s")
    print(dataset_summary(out, kind))
    if summary.failures:
        print(f"{len(summary.failures)} input(s) failed: see {out}/failures.parquet")


def _inspect(args: argparse.Namespace) -> int:
    from datagen.jobs.report import dataset_summary
    from datagen.supervise.inspect import draw_sample

    print(dataset_summary(args.data, "supervision", details=True))
    if args.picture is not None:
        draw_sample(args.data, args.picture, index=args.sample)
        print(f"picture of sample {args.sample}: {args.picture}")
    return 0


def _add_supervise(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "supervise",
        help="tetrahedralize meshes and write ground-truth L, M^-1 and KNN pair labels",
        description="Tetrahedralize every mesh under --meshes with fTetWild, compute the "
        "cotangent Laplacian and barycentric mass matrix with libigl, label each point's k "
        "nearest neighbours, and write DATA/supervision/part-NNNNN.parquet. Reruns skip "
        "committed shards; tet meshes are cached in DATA/cache/tets.",
    )
    parser.add_argument("--meshes", type=location, required=True,
                        help="folder (or pyarrow.fs URI) of mesh files")
    parser.add_argument("--out", type=location, required=True,
                        help="dataset folder or URI (DATA)")
    parser.add_argument("--k", type=int, default=32, help="neighbours per point (default 32)")
    parser.add_argument("--quality", choices=sorted(PRESETS), default="default",
                        help="fTetWild preset: fast (~2.3k tet vertices for a 13k-vertex body), "
                        "default (~3k), fine (~6.5k); default: %(default)s")
    for name, kind, text in (
        ("edge_length_fac", float, "target edge length as a fraction of the bbox diagonal"),
        ("epsilon", float, "envelope size as a fraction of the bbox diagonal"),
        ("stop_energy", float, "stop optimizing below this AMIPS energy"),
        ("num_opt_iter", int, "maximum optimization passes"),
    ):
        parser.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind, default=None,
                            help=f"fTetWild: {text} (overrides the preset)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the split assignment")
    add_job_options(parser, shard_size=8)
    parser.add_argument("--timeout", type=float, default=600.0,
                        help="seconds before one tetrahedralization is abandoned")
    parser.add_argument("--tet-threads", type=int, default=None,
                        help="fTetWild threads (default: all with one worker, else 1)")
    parser.set_defaults(func=_supervise)


def _add_characters(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "characters",
        help="random human bodies and poses from the anny body model",
        description="Write S x P watertight body meshes (one file per subject and pose) and "
        "metadata.parquet. Vertex i corresponds across all meshes of a run.",
    )
    parser.add_argument("--out", type=location, required=True,
                        help="folder (or pyarrow.fs URI) for the meshes")
    parser.add_argument("--subjects", type=int, default=4, help="random body shapes")
    parser.add_argument("--poses", type=int, default=4, help="random poses per subject")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    parser.add_argument("--topology", default="anny-noeyes-notongue",
                        help="anny topology (default: the single-piece watertight one)")
    add_engine_options(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=_characters)


def _add_creatures(commands: argparse._SubParsersAction) -> None:
    from datagen.creatures.registry import FAMILIES

    parser = commands.add_parser(
        "creatures",
        help="shape families of watertight non-human characters, several poses each",
        description="Write --per-family instances of each --family (manifold3d unions of "
        "capsules, ellipsoids, boxes and flat plates, meshed once in the rest pose), each in "
        "--poses poses made by skinning those vertices, so vertex i corresponds across the "
        "poses of an instance; and metadata.parquet with every drawn parameter. Families: "
        + "; ".join(f"{f.name} ({f.summary})" for f in FAMILIES.values())
        + ". Reruns skip finished instances.",
    )
    parser.add_argument("--out", type=location, required=True,
                        help="folder (or pyarrow.fs URI) for the meshes")
    parser.add_argument("--family", nargs="+", choices=list(FAMILIES), default=list(FAMILIES),
                        metavar="NAME", help="families to make (default: all)")
    parser.add_argument("--per-family", type=int, default=8,
                        help="instances per family (default: %(default)s)")
    parser.add_argument("--poses", type=int, default=4,
                        help="poses per instance, pose-00 the rest pose (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    parser.add_argument("--sheet", type=Path, default=None,
                        help="also draw a contact sheet PNG of pose-01 of up to four "
                        "instances per family")
    add_engine_options(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=_creatures)


def _add_inspect(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "inspect", help="counts, sizes, splits, label statistics and failures of a dataset",
        description="Summarize DATA and optionally draw one sample to a PNG.")
    parser.add_argument("data", type=Path, help="dataset folder written by supervise")
    parser.add_argument("--picture", type=Path, default=None,
                        help="PNG path: points coloured by mass and KNN edges by label")
    parser.add_argument("--sample", type=int, default=0, help="which sample to draw")
    parser.set_defaults(func=_inspect)


def _run(args: argparse.Namespace) -> int:
    from workflows.execute import run_workflow
    from workflows.recipe import load_workflow

    workflow = load_workflow(args.workflow)
    return run_workflow(workflow, args.out, engine=args.engine, address=args.address,
                        workers=args.workers, quiet=args.quiet)


def _add_run(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "run", help="run a workflow file: mesh source, supervise, render, in order",
        description="Run the stages a workflow TOML file names (see workflows/*.toml) into "
        "OUT/meshes, OUT/data and OUT/render, skipping committed units, so a rerun resumes. "
        "The file is checked first: an unknown key, a wrong type or a missing path is one "
        "line naming it.")
    parser.add_argument("workflow", type=Path, help="workflow file, e.g. workflows/demo.toml")
    parser.add_argument("--out", type=location, required=True,
                        help="output folder or pyarrow.fs URI")
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="local or ray (default: the file's engine, else local)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (default: the file's, else a local cluster)")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: the file's, else 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=_run)


def build_parser() -> argparse.ArgumentParser:
    """The `datagen` parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="datagen",
        description="Pop-Out Motion data generation: meshes in, versioned Parquet shards out.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_characters(commands)
    _add_creatures(commands)
    _add_supervise(commands)
    _add_inspect(commands)
    add_render_parsers(commands)
    _add_run(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `datagen` console script."""
    os.environ.setdefault("ANNY_CACHE_DIR", str(Path(".cache/anny").resolve()))
    os.environ.setdefault("WARP_CACHE_PATH", str(Path(".cache/warp").resolve()))
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, NotADirectoryError, ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: committed shards are kept; rerun the same command to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
