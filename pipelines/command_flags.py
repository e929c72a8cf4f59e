"""Command-line options that several `popout` commands share, defined once so that the same
flag means the same thing (and has the same default) everywhere: the BBW solver's settings, the
torch device and --quiet, the shipped models' checkpoints, a render folder and its meshes, and
how an image is reconstructed."""

from __future__ import annotations

import argparse
from pathlib import Path

from datagen.geometry import PRESETS
from pipelines.evaluation.methods import SolverSettings
from pipelines.shipped_models import DEFAULT_LAPLACIAN, DEFAULT_RECON, SHIPPED_TET_QUALITY


def add_solver_options(parser: argparse.ArgumentParser) -> None:
    """--eps, --bbw-tol and --bbw-workers: the BBW solve of every command that solves one."""
    defaults = SolverSettings()
    parser.add_argument("--eps", type=float, default=defaults.eps,
                        help="ridge of A = L M^-1 L + eps d I, relative to the median diagonal d "
                        f"of L M^-1 L (default {defaults.eps:g})")
    parser.add_argument("--bbw-tol", type=float, default=defaults.tol,
                        help=f"BBW tolerance in weight units (default {defaults.tol:g})")
    parser.add_argument("--bbw-workers", type=int, default=defaults.workers,
                        help="processes that solve the handles' BBW problems in parallel "
                        "(default: one per CPU when the problem has 500 or more free points)")


def solver_settings(args: argparse.Namespace) -> SolverSettings:
    """The SolverSettings of `add_solver_options`' flags."""
    return SolverSettings(eps=args.eps, tol=args.bbw_tol, workers=args.bbw_workers)


def add_run_options(parser: argparse.ArgumentParser, quiet: bool = True) -> None:
    """The solver's options, the networks' --device and (unless `quiet` is False) --quiet."""
    add_solver_options(parser)
    parser.add_argument("--device", default="cpu", help="torch device of the network(s)")
    if quiet:
        parser.add_argument("--quiet", action="store_true", help="no progress bar")


def add_model_options(parser: argparse.ArgumentParser, laplacian: bool = True) -> None:
    """--recon (and, with `laplacian`, --checkpoint), defaulting to the shipped models."""
    parser.add_argument("--recon", type=Path, default=DEFAULT_RECON,
                        help=f"reconstructor checkpoint (default models/{DEFAULT_RECON.name})")
    if laplacian:
        parser.add_argument("--checkpoint", type=Path, default=DEFAULT_LAPLACIAN,
                            help="Laplacian network checkpoint (default "
                            f"models/{DEFAULT_LAPLACIAN.name})")


def add_render_inputs(parser: argparse.ArgumentParser) -> None:
    """--shards (a `datagen render` folder), --meshes (its ground truth), --out and --split:
    the commands that score reconstructions of held-out renders."""
    parser.add_argument("--shards", type=Path, required=True, help="DATA/render folder")
    parser.add_argument("--meshes", type=Path, required=True,
                        help="the meshes folder `datagen render` read (ground truth)")
    parser.add_argument("--out", type=Path, required=True, help="results folder")
    parser.add_argument("--split", default="test", help="split to score (default: test)")
    parser.add_argument("--max-views", type=int, default=None,
                        help="score only N views, spread evenly over the split")


def add_reconstruction_options(parser: argparse.ArgumentParser, tets: bool = True) -> None:
    """--resolution of the occupancy grid and (with `tets`) --tet-quality of the fTetWild
    points, as `popout reconstruct` makes them."""
    parser.add_argument("--resolution", type=int, default=128,
                        help="occupancy grid points per axis of the marching cubes (default 128)")
    if tets:
        parser.add_argument("--tet-quality", choices=sorted(PRESETS),
                            default=SHIPPED_TET_QUALITY,
                            help="fTetWild preset of the reconstructed points, as `datagen "
                            "supervise --quality`: use the one the Laplacian network was "
                            f"trained on (default: {SHIPPED_TET_QUALITY}, the shipped "
                            "network's)")


def add_tet_cache_option(parser: argparse.ArgumentParser) -> None:
    """--tet-cache: where fTetWild's meshes of reconstructed surfaces are kept by content hash.
    fTetWild is not deterministic, so two commands give the same image for the same input only
    when they share this folder (`popout edit` and the deform-image run that reproduces it)."""
    parser.add_argument("--tet-cache", type=Path, default=None,
                        help="folder where fTetWild's meshes of reconstructed surfaces are kept "
                        "by content hash (fTetWild is not deterministic: commands that share "
                        "this folder give the same image for the same input; default: none "
                        "kept)")


# Points held at each handle's weight in image deformation (`handle_regions`): a few, because
# the learned Laplacian of a reconstruction can tie a single point to its neighbours by almost
# nothing, and a handle on such a point then moves nothing but itself (issue 22).
IMAGE_HANDLE_PIN = 4


def add_pin_option(parser: argparse.ArgumentParser) -> None:
    """--pin: how many reconstructed points each image handle holds at its weight."""
    parser.add_argument("--pin", type=int, default=IMAGE_HANDLE_PIN,
                        help="points each handle holds at its weight: the one under it and the "
                        f"nearest others (default {IMAGE_HANDLE_PIN}; 1 is a point handle, as in "
                        "the benchmarks); more than one keeps a handle from moving only itself "
                        "where the learned Laplacian barely connects its point")


def pin_count(args: argparse.Namespace) -> int:
    """--pin, checked."""
    if args.pin < 1:
        raise ValueError(f"--pin must be at least 1, got {args.pin}")
    return args.pin
