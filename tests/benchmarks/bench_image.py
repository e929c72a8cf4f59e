"""Seconds per stage of `popout deform-image` on an anny body at 512 x 512: reconstruct (the
surface, the points: decimation and fTetWild, the front depth), then the scene (front sheet,
hidden surface, inpainting), Laplacian prediction, BBW and render, for learned and
marching-cubes weights; the re-pose alone (what a drag on the `popout edit` page waits for);
then the image-space check of both results against the body deformed by its ground-truth
weights, and the identity round trip (targets = handles) against the input.

With trained models (models/reconstructor.pt and models/laplacian.pt, or --recon/--checkpoint)
the reconstruction is the reconstructor's. Without them it says so and times stand-ins: the
body's own mesh plays the marching-cubes surface, and the Laplacian network is freshly
initialised with the `small` (CPU) preset's architecture. Stage costs other than reconstruct
do not depend on training.

    .venv/bin/python tests/benchmarks/bench_image.py [--size 512] [--handles 8] [--seed 0]
        [--threads 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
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
from datagen.geometry.raycast import peel  # noqa: E402
from datagen.render.materials import AlbedoRanges, mesh_material  # noqa: E402
from pipelines.deform.blend import random_smooth_displacements  # noqa: E402
from pipelines.deform.handles import farthest_point_handles  # noqa: E402
from pipelines.evaluation.methods import SolverSettings  # noqa: E402
from pipelines.image.deformation import (  # noqa: E402
    STAGES,
    deform_image,
    pose,
    prepare_pose,
    prepare_scene,
)
from pipelines.image.ground_truth import image_scores  # noqa: E402
from pipelines.image.image_io import Picture, write_png  # noqa: E402
from pipelines.image.pixel_handles import (  # noqa: E402
    PixelHandles,
    handle_displacements,
    lift_handles,
)
from pipelines.image.weights import (  # noqa: E402
    WEIGHT_SOURCES,
    learned_solver,
    marching_cubes_solver,
)
from pipelines.inference.predict import inference_settings, load_model  # noqa: E402
from pipelines.reconstruction.reconstruct import (  # noqa: E402
    Reconstruction,
    front_depth,
    load_reconstructor,
    reconstruct_surface,
    tet_vertices,
)
from pipelines.shipped_models import DEFAULT_LAPLACIAN, DEFAULT_RECON  # noqa: E402
from pipelines.training.presets import preset  # noqa: E402
from tests.fixtures.scenes import (  # noqa: E402
    fresh_laplacian_checkpoint,
    ground_truth_deformation,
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
                            picture: Picture) -> tuple[Reconstruction, dict[str, float]]:
    """The ground-truth reconstruction, and the seconds of the parts of `reconstruct` that do
    not depend on training: the points (decimation and fTetWild) and the front depth."""
    start = time.perf_counter()
    points = tet_vertices(mesh)
    seconds = {"points": time.perf_counter() - start}
    start = time.perf_counter()
    recon = ground_truth_reconstruction(mesh, points, colours[np.asarray(
        mesh.kdtree.query(points)[1])], camera, picture)
    seconds["front depth"] = time.perf_counter() - start
    return recon, seconds


def timed_reconstruction(picture: Picture, model: torch.nn.Module
                         ) -> tuple[Reconstruction, dict[str, float]]:
    """`reconstruct` stage by stage: the surface, the points, the front depth."""
    start = time.perf_counter()
    surface = reconstruct_surface(picture.image, None, model)
    seconds = {"surface": time.perf_counter() - start}
    start = time.perf_counter()
    points = tet_vertices(surface.mesh)
    seconds["points"] = time.perf_counter() - start
    start = time.perf_counter()
    depth = front_depth(surface.mesh, surface.camera, surface.mask)
    seconds["front depth"] = time.perf_counter() - start
    return Reconstruction(surface.mesh, points, surface.colours(points), surface.camera,
                          surface.mask, surface.box, depth, surface.colours), seconds


def handle_pixels(mask: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Handles spread over the mask (FPS of its pixels, INSET from the edge) and targets
    displaced by a smooth random field up to 10% of the handles' extent."""
    rows, columns = np.nonzero(ndimage.binary_erosion(mask, iterations=INSET))
    flat = np.c_[columns, rows, np.zeros(len(rows))].astype(float)
    pixels = flat[farthest_point_handles(flat, count, seed)]
    moved = pixels + random_smooth_displacements(pixels, seed, 0.1)
    return pixels[:, :2], np.c_[np.round(moved[:, :2]), np.zeros(count)]


def picture_mask(mesh: trimesh.Trimesh, camera: Camera) -> np.ndarray:
    """The pixels the mesh covers from the camera."""
    return peel(mesh.vertices, mesh.faces, camera, 1).valid[0]


def truth_picture(mesh: trimesh.Trimesh, colours: np.ndarray, camera: Camera,
                  handles: PixelHandles, targets: np.ndarray,
                  settings: SolverSettings) -> Picture:
    """The body deformed by its ground-truth weights for the same handle pixels and targets
    (lifted on the body itself) and drawn with the input's camera and colours."""
    vertices = np.asarray(mesh.vertices)
    depth = front_depth(mesh, camera, picture_mask(mesh, camera))
    indices, depths = lift_handles(handles, depth, camera, vertices)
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
            recon, parts = timed_reconstruction(picture, load_reconstructor(args.recon))
            checkpoint = args.checkpoint
        else:
            print("no trained models: the reconstruction is the ground-truth mesh with its "
                  "fTetWild points; the Laplacian network is freshly initialised (`small`); "
                  "reconstruct is timed only in its training-independent parts")
            recon, parts = stand_in_reconstruction(mesh, colours, camera, picture)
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
        print(f"{'weights':<16}{'reconstruct':>12}" + "".join(f"{s:>11}" for s in STAGES)
              + f"{'total':>9}{'re-pose':>9}")
        results = {}
        for name in WEIGHT_SOURCES:
            results[name] = deform_image(picture, recon, handles, targets, solvers[name])
            seconds = results[name].seconds
            posed = prepare_pose(prepare_scene(picture, recon), handles, solvers[name](recon))
            start = time.perf_counter()
            pose(posed, targets)
            repose = time.perf_counter() - start
            print(f"{name:<16}{recon_seconds:>12.2f}"
                  + "".join(f"{seconds[s]:>11.2f}" for s in STAGES)
                  + f"{recon_seconds + sum(seconds.values()):>9.2f}{repose:>9.3f}")
        identity = pose(posed, np.c_[pixels, np.zeros(len(pixels))])
        alpha = picture.image[..., 3] > 0
        error = (identity[..., :3].astype(float) - picture.rgb)[alpha]
        psnr = 10 * np.log10(255.0 ** 2 / max(float((error ** 2).mean()), 1e-12))
        both = (identity[..., 3] > 127) & picture.mask
        iou = both.sum() / ((identity[..., 3] > 127) | picture.mask).sum()
        print(f"identity round trip: PSNR {psnr:.1f} dB on the object, alpha IoU {iou:.4f}")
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
