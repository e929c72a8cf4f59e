"""`popout deform-image` and `popout image-benchmark`: the parsers and the handlers
(registered in `pipelines.cli`)."""

from __future__ import annotations

import argparse
import time
from functools import partial
from pathlib import Path

from tqdm import tqdm

from datagen.geometry import PRESETS
from pipelines.command_flags import (
    add_model_options,
    add_pin_option,
    add_reconstruction_options,
    add_render_inputs,
    add_run_options,
    add_tet_cache_option,
    pin_count,
    solver_settings,
)
from pipelines.evaluation.baselines import BaselineFailure
from pipelines.image.benchmark import TRUTH_QUALITY, BenchmarkSettings, run_benchmark
from pipelines.image.benchmark_report import write_report
from pipelines.image.deformation import STAGES, deform_image
from pipelines.image.image_io import read_picture, write_gif, write_png
from pipelines.image.pixel_handles import read_pixel_handles, read_pixel_targets
from pipelines.image.weights import (
    LEARNED,
    MARCHING_CUBES,
    WEIGHT_SOURCES,
    learned_solver,
    marching_cubes_solver,
)
from pipelines.inference.predict import inference_settings, load_model
from pipelines.reconstruction.reconstruct import load_reconstructor, reconstruct
from pipelines.shipped_models import require_model

# Frames of --gif when --frames is not given.
DEFAULT_FRAMES = 12


def _deform_image(args: argparse.Namespace) -> int:
    picture = read_picture(args.image, args.mask)
    handles = read_pixel_handles(args.handles, picture.mask)
    targets = read_pixel_targets(args.targets, len(handles.pixels))
    settings = solver_settings(args)
    frames = args.frames if args.frames is not None else DEFAULT_FRAMES if args.gif else 1
    if frames < 1:
        raise ValueError("--frames must be at least 1")
    recon_path = require_model(args.recon, "reconstructor")
    if args.weights_from == LEARNED:
        checkpoint = require_model(args.checkpoint, "Laplacian network")
        model, _ = load_model(checkpoint, args.device)
        solver = partial(learned_solver, model=model, inference=inference_settings(checkpoint),
                         settings=settings, pin=pin_count(args))
    else:
        solver = partial(marching_cubes_solver, settings=settings, cache_dir=args.tet_cache,
                         pin=pin_count(args))
    recon_model = load_reconstructor(recon_path)
    # leave=False: the bar clears itself, so an error stays one line.
    bar = tqdm(total=4 + frames, desc="deform-image", unit="stage", disable=args.quiet,
               leave=False)
    try:
        start = time.perf_counter()
        recon = reconstruct(picture.image, picture.reconstructor_mask, recon_model,
                            resolution=args.resolution, tet_quality=args.tet_quality,
                            tet_cache=args.tet_cache)
        reconstructed = time.perf_counter() - start
        bar.set_postfix_str("reconstruct")
        bar.update()
        result = deform_image(picture, recon, handles, targets, solver, frames,
                              lambda stage: (bar.set_postfix_str(stage), bar.update()))
    except BaselineFailure as exc:
        raise ValueError(str(exc)) from exc
    finally:
        bar.close()
    write_png(args.out, result.frames[-1])
    if args.gif is not None:
        write_gif(args.gif, result.frames)
    if args.figure is not None:
        from pipelines.image.figures import run_figure

        run_figure(picture.image, result.frames[-1], handles.pixels, targets, recon.mesh,
                   recon.camera, args.figure)
    timing = ", ".join(f"{stage} {result.seconds[stage]:.1f} s" for stage in STAGES)
    print(f"deformed {args.image} with {len(result.handles)} handles ({args.weights_from} "
          f"weights) -> {args.out}" + (f" and {args.gif}" if args.gif else "")
          + f"; reconstruct {reconstructed:.1f} s, {timing}")
    return 0


def add_deform_image(commands: argparse._SubParsersAction) -> None:
    """Register `deform-image`."""
    parser = commands.add_parser(
        "deform-image", help="deform the object in an image as if it were 3D",
        description="Reconstruct the object (the image's alpha channel or --mask) in 3D, lift "
        "each handle pixel (any pixel of the object) to the front-most reconstructed surface "
        "point under it, solve bounded biharmonic weights on the reconstructed points (learned "
        "Laplacian, or the reconstruction's marching-cubes tet mesh), move the handles to "
        "their targets and draw the deformed object with the same camera: the input's own "
        "pixels move with their surface points (targets equal to the handles give the input "
        "back), surfaces the input hid take the reconstruction's colours, the uncovered "
        "background is inpainted. An RGBA input gives an RGBA output whose alpha is the "
        "deformed object's.")
    parser.add_argument("image", type=Path, help="input image (PNG; RGBA, or RGB with --mask)")
    parser.add_argument("--handles", type=Path, required=True,
                        help="text file, one handle per line: pixel 'u v' (column, row) on "
                        "the object")
    parser.add_argument("--targets", type=Path, required=True,
                        help="text file, one line per handle in order: 'u v' (the handle keeps "
                        "its depth) or 'u v dz' (dz in pixels at the handle's depth, positive "
                        "away from the camera)")
    parser.add_argument("--out", type=Path, required=True, help="deformed image (PNG)")
    parser.add_argument("--gif", type=Path, default=None,
                        help="also write the motion from rest to target as a GIF")
    parser.add_argument("--figure", type=Path, default=None,
                        help="also write a picture: input with handles, deformed, and the "
                        "reconstruction from the side (PNG)")
    parser.add_argument("--frames", type=int, default=None,
                        help=f"frames of the motion (default {DEFAULT_FRAMES} with --gif, "
                        "else 1: only the target)")
    parser.add_argument("--mask", type=Path, default=None,
                        help="the object's mask (white on black), instead of the alpha channel")
    add_model_options(parser)
    parser.add_argument("--weights-from", default=LEARNED, choices=WEIGHT_SOURCES,
                        help="learned: BBW on the network's Laplacian of the reconstructed "
                        "points (default); marching_cubes: on the reconstruction's own surface, "
                        "tetrahedralized (fTetWild) with libigl's cotangent Laplacian")
    add_reconstruction_options(parser)
    add_tet_cache_option(parser)
    add_pin_option(parser)
    add_run_options(parser)
    parser.set_defaults(func=_deform_image)


def _image_benchmark(args: argparse.Namespace) -> int:
    settings = BenchmarkSettings(
        handles=args.handles, seed=args.seed, resolution=args.resolution,
        tet_quality=args.tet_quality, truth_quality=args.truth_quality,
        solver=solver_settings(args))
    recon_model = load_reconstructor(require_model(args.recon, "reconstructor"))
    checkpoint = require_model(args.checkpoint, "Laplacian network")
    model, _ = load_model(checkpoint, args.device)
    solvers = {
        LEARNED: partial(learned_solver, model=model, inference=inference_settings(checkpoint),
                         settings=settings.solver),
        MARCHING_CUBES: partial(marching_cubes_solver, settings=settings.solver),
    }
    weight_rows, image_rows, figures = run_benchmark(
        args.shards, args.meshes, recon_model, solvers, settings, split=args.split,
        max_views=args.max_views, keep=args.figure_views, progress=not args.quiet)
    print(write_report(args.out, weight_rows, image_rows, figures, list(solvers), settings,
                       args.split), end="")
    print(f"-> {args.out}")
    return 0


def add_image_benchmark(commands: argparse._SubParsersAction) -> None:
    """Register `image-benchmark`."""
    parser = commands.add_parser(
        "image-benchmark", help="the paper's Table 3 and the image check on held-out renders",
        description="Reconstruct every orthographic view of a split of `datagen render` "
        "shards from its image and mask alone, put farthest-point handles on the "
        "reconstructed points and score the learned Laplacian's and the reconstruction's "
        "marching-cubes mesh's bounded biharmonic weights (Weight L1 x100) against the ground "
        "truth: the view's mesh tetrahedralized with libigl's operators, carried to the "
        "points. The image check draws the ground-truth mesh deformed by its ground-truth "
        "weights (random smooth handle displacements) against deform-image's drawing with "
        "each method's weights: mask IoU, PSNR, SSIM. Writes table3.csv, table3_per_view.csv, "
        "image_check.csv, table3.md and figures/ into --out.")
    add_render_inputs(parser)
    add_model_options(parser)
    parser.add_argument("--handles", type=int, default=32,
                        help="farthest-point handles per view (default 32, the paper's)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the handles and their displacements (default 0)")
    add_reconstruction_options(parser)
    parser.add_argument("--truth-quality", choices=sorted(PRESETS), default=TRUTH_QUALITY,
                        help="fTetWild preset of the ground-truth meshes (default: "
                        f"{TRUTH_QUALITY}, the preset of the Laplacian network's labels)")
    parser.add_argument("--figure-views", type=int, default=2,
                        help="views drawn as Figure 1 under figures/ (default 2)")
    add_run_options(parser)
    parser.set_defaults(func=_image_benchmark)
