"""`datagen`: the data-generation command line (characters, supervise, inspect, render...).

Every stage is a command from STAGES, the registry of stages: its flags are the fields of
option dataclasses (`schemas.options`), so `workflows` checks a workflow file's tables against
the same declarations and calls the same `run` with the same values, on an engine it shares,
without building or parsing a command line. `datagen run` (workflow files) is added by
`workflows.cli`, which owns the console script.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from datagen.geometry.tetwild import PRESETS, TetParams
from datagen.jobs.job_flags import JobOptions, add_job_options
from datagen.jobs.mesh_command import run_mesh_stage
from datagen.render.cli import OPTIONS as RENDER_OPTIONS
from datagen.render.cli import add_render_parsers, render_command
from schemas.engines import Engine, add_engine_options, command_engine
from schemas.options import Option, OptionFlag, add_options, option, option_flags
from schemas.storage import local_folder, location

Flags = tuple[tuple[type, Mapping[str, Option] | None], ...]
Run = Callable[[argparse.Namespace, Engine | None], int]


@dataclass(frozen=True)
class StageCommand:
    """A `datagen` stage: the option dataclasses whose fields are its flags, the mean shard size
    of a runner stage (None for a mesh source that is not one), and `run`, which takes the
    parsed values and the engine to share (None: the one its engine flags name)."""

    name: str
    flags: Flags
    run: Run
    shard_size: int | None = None

    def options(self) -> list[OptionFlag]:
        """Every flag the option dataclasses declare, in order."""
        return [flag for cls, specs in self.flags for flag in option_flags(cls, specs)]

    def namespace(self, values: Mapping[str, Any]) -> argparse.Namespace:
        """What `datagen NAME` parses from flags that give `values` (by flag destination): the
        flags not given hold their defaults, the engine flags name the local engine."""
        unset = {flag.dest: flag.unset for flag in self.options()}
        engine = {"engine": "local", "address": None, "workers": 1}
        shard = {} if self.shard_size is None else {"shard_size": self.shard_size}
        return argparse.Namespace(**{**unset, **engine, **shard, **values})


@dataclass(frozen=True)
class CharactersOptions:
    """`datagen characters`: S x P anny bodies."""

    out: str | Path = field(metadata=option("folder (or pyarrow.fs URI) for the meshes",
                                            parse=location))
    subjects: int = field(default=4, metadata=option("random body shapes"))
    poses: int = field(default=4, metadata=option("random poses per subject"))
    seed: int = field(default=0, metadata=option("seed of every random draw"))
    topology: str = field(default="anny-noeyes-notongue", metadata=option(
        "anny topology (the default is the single-piece watertight one)"))
    quiet: bool = field(default=False, metadata=option("no progress bar"))


@dataclass(frozen=True)
class CreaturesOptions:
    """`datagen creatures`: which shape families, how many instances and poses, and where."""

    out: str | Path = field(metadata=option("folder (or pyarrow.fs URI) for the meshes",
                                            parse=location))
    family: tuple[str, ...] = field(default=(), metadata=option(
        "families to make (see the description)", metavar="NAME", shown_default="all"))
    per_family: int = field(default=8, metadata=option("instances per family"))
    poses: int = field(default=4, metadata=option("poses per instance, pose-00 the rest pose"))
    seed: int = field(default=0, metadata=option("seed of every random draw"))
    sheet: Path | None = field(default=None, metadata=option(
        "also draw a contact sheet PNG of pose-01 of up to four instances per family",
        parse=Path))
    quiet: bool = field(default=False, metadata=option("no progress bar"))


@dataclass(frozen=True)
class SuperviseOptions:
    """`datagen supervise`: what is tetrahedralized how, and where the shards go."""

    meshes: str | Path = field(metadata=option("folder (or pyarrow.fs URI) of mesh files",
                                               parse=location))
    out: str | Path = field(metadata=option("dataset folder or URI (DATA)", parse=location))
    k: int = field(default=32, metadata=option("neighbours per point"))
    quality: str = field(default="default", metadata=option(
        "fTetWild preset: fast (~2.3k tet vertices for a 13k-vertex body), default (~3k), "
        "fine (~6.5k)", choices=sorted(PRESETS)))
    edge_length_fac: float | None = field(default=None, metadata=option(
        "fTetWild: target edge length as a fraction of the bbox diagonal (overrides the "
        "preset)"))
    epsilon: float | None = field(default=None, metadata=option(
        "fTetWild: envelope size as a fraction of the bbox diagonal (overrides the preset)"))
    stop_energy: float | None = field(default=None, metadata=option(
        "fTetWild: stop optimizing below this AMIPS energy (overrides the preset)"))
    num_opt_iter: int | None = field(default=None, metadata=option(
        "fTetWild: maximum optimization passes (overrides the preset)"))
    seed: int = field(default=0, metadata=option("seed of the split assignment"))
    timeout: float = field(default=600.0, metadata=option(
        "seconds before one tetrahedralization is abandoned"))
    tet_threads: int | None = field(default=None, metadata=option(
        "fTetWild threads (default: all with one worker, else 1)"))


def _characters(args: argparse.Namespace, engine: Engine | None = None) -> int:
    from datagen.characters.writer import write_characters

    with command_engine(args, engine) as runner:
        metadata = write_characters(args.out, args.subjects, args.poses, args.seed,
                                    topology=args.topology, progress=not args.quiet,
                                    engine=runner)
    print(f"wrote {args.subjects * args.poses} meshes to {args.out} (metadata: {metadata})")
    return 0


def _creatures(args: argparse.Namespace, engine: Engine | None = None) -> int:
    from datagen.creatures.registry import FAMILIES
    from datagen.creatures.writer import write_creatures

    with command_engine(args, engine) as runner:
        summary = write_creatures(args.out, list(args.family or FAMILIES), args.per_family,
                                  args.poses, args.seed, progress=not args.quiet,
                                  engine=runner)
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
    return TetParams(**{**asdict(preset), **overrides})


def _tet_threads(args: argparse.Namespace) -> int:
    """All cores for a single local worker; one thread each when workers share the cores."""
    if args.tet_threads is not None:
        return args.tet_threads
    return 0 if args.engine == "local" and args.workers <= 1 else 1


def _supervise(args: argparse.Namespace, engine: Engine | None = None) -> int:
    from datagen.supervise.stage import supervision_stage

    stage = supervision_stage(
        k=args.k,
        tet=_tet_params(args),
        seed=args.seed,
        split_by=args.split_by,
        split_fractions=tuple(args.split_fractions),
        shard_size=args.shard_size,
        cache_dir=local_folder(args.out, "cache", "tets"),
        timeout=args.timeout,
        threads=_tet_threads(args),
    )
    return run_mesh_stage(stage, args, engine)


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
        "nearest neighbours, and write DATA/supervision/part-*.parquet. Reruns skip "
        "committed shards; tet meshes are cached in DATA/cache/tets.",
    )
    add_options(parser, SuperviseOptions)
    add_job_options(parser, shard_size=STAGES["supervise"].shard_size)
    parser.set_defaults(func=_supervise)


def _add_characters(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "characters",
        help="random human bodies and poses from the anny body model",
        description="Write S x P watertight body meshes (one file per subject and pose) and "
        "metadata.parquet. Vertex i corresponds across all meshes of a run.",
    )
    add_options(parser, CharactersOptions)
    add_engine_options(parser)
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
    add_options(parser, CreaturesOptions)
    add_engine_options(parser)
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


STAGES: dict[str, StageCommand] = {
    "characters": StageCommand("characters", ((CharactersOptions, None),), _characters),
    "creatures": StageCommand("creatures", ((CreaturesOptions, None),), _creatures),
    "supervise": StageCommand("supervise", ((SuperviseOptions, None), (JobOptions, None)),
                              _supervise, shard_size=8),
    "render": StageCommand("render", (*RENDER_OPTIONS.items(), (JobOptions, None)),
                           render_command, shard_size=4),
}


def build_parser(*extensions: Callable[[argparse._SubParsersAction], None]
                 ) -> argparse.ArgumentParser:
    """The `datagen` parser with every stage command and `inspect`, then what each extension
    adds to its commands (`workflows.cli` adds `run`)."""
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
    for extend in extensions:
        extend(commands)
    return parser


def run_command(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse `argv` with `parser` and run the chosen command; a user's error is one line
    (exit 2), an interrupt keeps what is committed (exit 130)."""
    os.environ.setdefault("ANNY_CACHE_DIR", str(Path(".cache/anny").resolve()))
    os.environ.setdefault("WARP_CACHE_PATH", str(Path(".cache/warp").resolve()))
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, NotADirectoryError, ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: committed shards are kept; rerun the same command to resume",
              file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    """The stage commands without `run` (the `datagen` console script is `workflows.cli`)."""
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
