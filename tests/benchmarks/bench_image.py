"""Seconds per stage of `popout deform-image` on an anny body at 512 x 512: reconstruct,
Laplacian prediction, BBW, render, inpaint, for learned and marching-cubes weights; then the
image-space check of both results against the body deformed by its ground-truth weights.

With trained models (models/recon.pt and models/laplacian.pt, or --recon/--checkpoint) the
reconstruction is the reconstructor's. Without them it says so and times stand-ins: the body's
own mesh plays the marching-cubes surface, "reconstruct" is what a fresh reconstructor costs
(encoding and the coarse occupancy grid, which finds no surface untrained, then fTetWild's
points and the texture branch at them), and the Laplacian network is freshly initialised with
the `small` (CPU) preset's architecture. Stage costs other than reconstruct do not depend on
training.

    .venv/bin/python tests/benchmarks/bench_image.py [--size 512] [--handles 8] [--seed 0]
        [--threads 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy import ndimage

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / ".cache/anny"))
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".cache/warp"))

from datagen.characters.writer import write_characters  # noqa: E402
from datagen.geometry import load_mesh  # noqa: E402
from datagen.geometry.cameras import Camera  # noqa: E402
from datagen.render.materials import AlbedoRanges, mesh_material  # noqa: E402
from pipelines.deform.blend import random_smooth_displacements  # noqa: E402
from pipelines.deform.handles import farthest_point_handles  # noqa: E402
from pipelines.evaluation.methods import SolverSettings  # noqa: E402
from pipelines.image.check import ground_truth_deformation, image_scores  # noqa: E402
from pipelines.image.deformation import STAGES, deform_image  # noqa: E402
from pipelines.image.image_io import Picture, write_png  # noqa: E402
from pipelines.image.pixel_handles import (  # noqa: E402
    PixelHandles,
    handle_displacements,
    lift_handles,
)
from pipelines.image.raster import rasterize  # noqa: E402
from pipelines.image.weights import (  # noqa: E402
    WEIGHT_SOURCES,
    learned_solver,
    marching_cubes_solver,
)
from pipelines.inference.predict import inference_settings, load_model  # noqa: E402
from pipelines.reconstruction.checkpoints import save_recon_checkpoint  # noqa: E402
from pipelines.reconstruction.config import recon_preset  # noqa: E402
from pipelines.reconstruction.model import ReconModel  # noqa: E402
from pipelines.reconstruction.reconstruct import (  # noqa: E402
    Reconstruction,
    load_reconstructor,
    reconstruct,
    tet_vertices,
    texture,
)
from pipelines.shipped_models import DEFAULT_LAPLACIAN, DEFAULT_RECON  # noqa: E402
from pipelines.training.presets import preset  # noqa: E402
from tests.fixtures.scenes import (  # noqa: E402
    fresh_laplacian_checkpoint,
    ground_truth_reconstruction,
    render,
    side_camera,
)

# anny bodies face -y: the camera looks at the front.
FRONT = np.array([0.0, -1.0, 0.0])
# Handles keep this many pixels from the silhouette.
INSET = 4


def body_picture(folder: Path, size: int, seed: int
                 ) -> tuple[trimesh.Trimesh, np.ndarray, Camera, Picture]:
    """An anny body (from the characters stage), its random albedo, camera and picture."""
    write_characters(folder, 1, 1, seed=seed, progress=False)
    mesh = load_mesh(next(folder.rglob("*.ply")))
    colours = mesh_material(mesh, np.random.default_rng(seed), AlbedoRanges()).vertex_colors
    camera = side_camera(mesh, size, FRONT)
    return mesh, colours, camera, render(mesh.vertices, mesh.faces, colours, camera)


def stand_in_reconstruction(mesh: trimesh.Trimesh, colours: np.ndarray, camera: Camera,
                            picture: Picture, scratch: Path, seed: int
                            ) -> tuple[Reconstruction, dict[str, float], ReconModel]:
    """The ground-truth reconstruction, a fresh `cpu` reconstructor, and the seconds of the
    parts of `reconstruct` that do not depend on training: fTetWild's points of the surface
    and the texture branch at them (an untrained occupancy field has an arbitrary surface, so
    the grid and marching cubes are not timed)."""
    torch.manual_seed(seed)
    config, _ = recon_preset("cpu")
    path = scratch / "recon.pt"
    save_recon_checkpoint(path, {"model_config": config.to_json(),
                                 "model": ReconModel(config).state_dict()})
    model = load_reconstructor(path)
    start = time.perf_counter()
    points = tet_vertices(mesh)
    seconds = {"fTetWild points": time.perf_counter() - start}
    start = time.perf_counter()
    texture(model, picture.image, camera, points)
    seconds["texture at points"] = time.perf_counter() - start
    nearest = np.asarray(mesh.kdtree.query(points)[1])
    recon = ground_truth_reconstruction(mesh, points, colours[nearest], camera, picture)
    return recon, seconds, model


def handle_pixels(mask: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Handles spread over the mask (FPS of its pixels, INSET from the edge) and targets
    displaced by a smooth random field up to 10% of the handles' extent."""
    rows, columns = np.nonzero(ndimage.binary_erosion(mask, iterations=INSET))
    flat = np.c_[columns, rows, np.zeros(len(rows))].astype(float)
    pixels = flat[farthest_point_handles(flat, count, seed)]
    moved = pixels + random_smooth_displacements(pixels, seed, 0.1)
    return pixels[:, :2], np.c_[np.round(moved[:, :2]), np.zeros(count)]


def truth_picture(mesh: trimesh.Trimesh, colours: np.ndarray, camera: Camera,
                  handles: PixelHandles, targets: np.ndarray,
                  settings: SolverSettings) -> Picture:
    """The body deformed by its ground-truth weights for the same handle pixels and targets
    (lifted on the body itself) and drawn with the input's camera and colours."""
    vertices = np.asarray(mesh.vertices)
    fragments = rasterize(vertices, mesh.faces, camera)
    indices, depths = lift_handles(handles, fragments, camera, vertices)
    moved = ground_truth_deformation(mesh, vertices[indices], handle_displacements(
        handles.pixels, targets, depths, camera), settings)
    return render(moved, mesh.faces, colours, camera)


def main() -> None:
    """Build the scene, run deform-image once per weight source, print seconds per stage."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--handles", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--recon", type=Path, default=DEFAULT_RECON)
    parser.add_argument("--checkpoint", type=Path, default=DEFAULT_LAPLACIAN)
    parser.add_argument("--out", type=Path, default=None, help="write input and outputs here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory(prefix="bench-image-") as folder:
        scratch = Path(folder)
        mesh, colours, camera, picture = body_picture(scratch / "meshes", args.size, args.seed)
        trained = args.recon.is_file() and args.checkpoint.is_file()
        print(f"anny body: {len(mesh.vertices)} vertices; image {args.size} x {args.size}, "
              f"{int(picture.mask.sum())} object pixels")
        if trained:
            recon_model = load_reconstructor(args.recon)
            start = time.perf_counter()
            recon = reconstruct(picture.image, None, recon_model)
            parts = {"reconstruct": time.perf_counter() - start}
            checkpoint = args.checkpoint
        else:
            print("no trained models: the reconstruction is the ground-truth mesh with its "
                  "fTetWild points; the networks are freshly initialised (reconstructor `cpu`, "
                  "Laplacian `small`); reconstruct is timed only in its training-independent "
                  "parts (no occupancy grid, no marching cubes)")
            recon, parts, recon_model = stand_in_reconstruction(
                mesh, colours, camera, picture, scratch, args.seed)
            checkpoint = fresh_laplacian_checkpoint(scratch / "laplacian.pt",
                                                    preset("small")[0], args.seed)
        recon_seconds = sum(parts.values())
        print("reconstruct: " + ", ".join(f"{k} {v:.2f} s" for k, v in parts.items()))
        print(f"{len(recon.points)} reconstructed points, {len(recon.mesh.faces)} faces")
        pixels, targets = handle_pixels(recon.mask, args.handles, args.seed)
        handles = PixelHandles(Path("handles"), pixels, np.arange(1, args.handles + 1))
        model, _ = load_model(checkpoint)
        settings = SolverSettings()
        solvers = {
            "learned": lambda r: learned_solver(r, model, inference_settings(checkpoint),
                                                settings),
            "marching_cubes": lambda r: marching_cubes_solver(r, settings),
        }
        hidden = partial(texture, recon_model, picture.image, recon.camera)
        print(f"{'weights':<16}{'reconstruct':>12}" + "".join(f"{s:>11}" for s in STAGES)
              + f"{'total':>9}")
        results = {}
        for name in WEIGHT_SOURCES:
            results[name] = deform_image(picture, recon, handles, targets, solvers[name], hidden)
            seconds = results[name].seconds
            print(f"{name:<16}{recon_seconds:>12.2f}"
                  + "".join(f"{seconds[s]:>11.2f}" for s in STAGES)
                  + f"{recon_seconds + sum(seconds.values()):>9.2f}")
        truth = truth_picture(mesh, colours, camera, handles, targets, settings)
        print("image check against the ground-truth deformation (mask IoU, PSNR and SSIM on "
              "the object):")
        for name, result in results.items():
            ours = result.frames[-1]
            scores = image_scores(ours[..., :3], ours[..., 3] > 0, truth.rgb, truth.mask)
            print(f"{name:<16}IoU {scores.mask_iou:.3f}  PSNR {scores.psnr:.1f} dB  "
                  f"SSIM {scores.ssim:.3f}")
            if args.out is not None:
                write_png(args.out / f"deformed_{name}.png", ours)
        if args.out is not None:
            write_png(args.out / "truth.png", truth.image)
        if args.out is not None:
            write_png(args.out / "input.png", picture.image)


if __name__ == "__main__":
    main()
