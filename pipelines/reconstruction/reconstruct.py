"""Reconstructing the object of one image: the interface image deformation codes against.

The image is cropped to its mask exactly as training cropped renders, and seen through
`framing_camera`, the orthographic camera framed on the mask (the image needs no camera).
Occupancy is evaluated on a grid over the crop's normalized cube [-1, 1]^3 (coarse to fine:
the network runs at full resolution only near the coarse surface), marching cubes
(scikit-image) turns it into a mesh, fTetWild fills the mesh, and its vertices with texture
colours are the point cloud: the distribution the Laplacian network was trained on.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy import ndimage
from skimage.measure import marching_cubes

from datagen.geometry.cameras import Camera
from datagen.geometry.errors import InputError
from datagen.geometry.tetwild import PRESETS, tetrahedralize
from pipelines.reconstruction.checkpoints import load_recon_checkpoint, model_from_state
from pipelines.reconstruction.crop import (
    CropBox,
    crop_box,
    crop_camera,
    framing_camera,
    from_ndc,
    object_mask,
    to_ndc,
)
from pipelines.reconstruction.data import network_input
from pipelines.reconstruction.model import ImageFeatures, ReconModel
from pipelines.shipped_models import SHIPPED_TET_QUALITY
from schemas.conventions import to_unit_sphere

LEVEL = 0.5
# The coarse grid has a quarter of the points per axis (at least MIN_COARSE); the network runs
# at full resolution only within one coarse cell of a coarse sign change.
COARSE_FACTOR, MIN_COARSE = 4, 16
CHUNK = 65536


@dataclass
class Reconstruction:
    """One image's reconstruction.

    Attributes
    ----------
    mesh
        Marching-cubes surface, in the camera's world frame (z up, y away from the viewer,
        one unit = half the crop's side).
    points
        (n, 3) float64 fTetWild vertices of `mesh`: the Laplacian network's input distribution.
    colors
        (n, 3) RGB in [0, 1] from the texture branch at `points`.
    camera
        Maps world points to the input image's pixels (`datagen.geometry.cameras.project`).
    mask
        (H, W) bool, the object's mask in the input image.
    box
        The square crop of the image the network saw.
    """

    mesh: trimesh.Trimesh
    points: np.ndarray
    colors: np.ndarray
    camera: Camera
    mask: np.ndarray
    box: CropBox


def load_reconstructor(path: Path | str) -> ReconModel:
    """The reconstructor of a `train recon` checkpoint, in eval mode on the CPU; a one-line
    ValueError for a missing, corrupt or foreign file."""
    return model_from_state(load_recon_checkpoint(Path(path)))


def image_layers(image: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """RGB premultiplied by coverage (H, W, 3) and coverage in [0, 1] (H, W) of an (H, W, 3|4)
    uint8 image whose object is its alpha channel or `mask` (bool or 8-bit; it wins over alpha);
    one-line ValueErrors for anything else."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"the image must be (H, W, 3) or (H, W, 4) uint8, not {image.shape} "
                         f"{image.dtype}")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != image.shape[:2]:
            raise ValueError(f"the mask is {mask.shape} but the image is {image.shape[:2]}")
        coverage = object_mask(mask).astype(np.float32)
    elif image.shape[2] == 4:
        coverage = image[..., 3].astype(np.float32) / 255.0
    else:
        raise ValueError("the image has no alpha channel and no mask was given: the object "
                         "must be the alpha channel or a mask (--mask MASK.png)")
    if not (coverage > 0.5).any():
        raise ValueError("the object's mask is empty: no pixel is covered")
    return image[..., :3].astype(np.float32) * coverage[..., None], coverage


def encode_image(model: ReconModel, image: np.ndarray,
                 mask: np.ndarray | None) -> tuple[ImageFeatures, CropBox, np.ndarray]:
    """The model's features of an image cropped to its mask (see `image_layers`), the crop and
    the boolean mask."""
    premultiplied, coverage = image_layers(image, mask)
    binary = coverage > 0.5
    box = crop_box(binary, model.config.crop_margin)
    size = model.config.image_size
    pixels = torch.from_numpy(network_input(premultiplied, coverage, box, size))[None]
    device = next(model.parameters()).device
    with torch.no_grad():
        return model.encode(pixels.to(device)), box, binary


def _run(model: ReconModel, features: ImageFeatures, ndc: np.ndarray,
         what: str) -> np.ndarray:
    """Occupancy probabilities (n,) or colours (n, 3) at normalized points, in chunks."""
    device = next(model.parameters()).device
    out = []
    with torch.no_grad():
        for start in range(0, len(ndc), CHUNK):
            part = torch.from_numpy(ndc[start:start + CHUNK].astype(np.float32))[None].to(device)
            if what == "occupancy":
                out.append(torch.sigmoid(model.occupancy_logits(features, part)[-1, 0]))
            else:
                out.append(model.colours(features, part)[0])
    return torch.cat(out).cpu().numpy().astype(np.float64)


def _grid(axis: np.ndarray) -> np.ndarray:
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)


def occupancy_grid(model: ReconModel, features: ImageFeatures, resolution: int) -> np.ndarray:
    """Occupancy probabilities (r, r, r) at `np.linspace(-1, 1, r)` along each normalized axis:
    a coarse grid everywhere, trilinearly refined, and the network itself near its surface."""
    coarse_n = max(MIN_COARSE, resolution // COARSE_FACTOR)
    if coarse_n >= resolution:
        return _run(model, features, _grid(np.linspace(-1, 1, resolution)),
                    "occupancy").reshape((resolution,) * 3)
    coarse = _run(model, features, _grid(np.linspace(-1, 1, coarse_n)),
                  "occupancy").reshape((coarse_n,) * 3)
    inside = coarse > LEVEL
    cube = np.ones((3, 3, 3), dtype=bool)
    near = ndimage.binary_dilation(ndimage.binary_dilation(inside, cube) & ~ndimage.binary_erosion(
        inside, cube, border_value=0), cube)
    position = np.arange(resolution) * (coarse_n - 1) / (resolution - 1)
    fine = ndimage.map_coordinates(coarse, np.stack(np.meshgrid(position, position, position,
                                                                indexing="ij")), order=1)
    nearest = np.rint(position).astype(int)
    todo = near[np.ix_(nearest, nearest, nearest)]
    axis = np.linspace(-1, 1, resolution)
    index = np.argwhere(todo)
    fine[todo] = _run(model, features, axis[index], "occupancy")
    return fine


def reconstruct_surface(image: np.ndarray, mask: np.ndarray | None, model: ReconModel, *,
                        resolution: int = 128) -> tuple[trimesh.Trimesh, Camera, np.ndarray,
                                                        CropBox]:
    """The marching-cubes surface (world frame of the returned framing camera), the camera,
    the boolean mask and the crop; ValueError when the field has no surface."""
    if resolution < 8:
        raise ValueError("the grid resolution must be at least 8")
    features, box, binary = encode_image(model, image, mask)
    field = occupancy_grid(model, features, resolution)
    if not (field.min() < LEVEL < field.max()):
        raise ValueError("the reconstructor's occupancy never crosses 1/2 on the grid: no "
                         "surface (an untrained or mismatched checkpoint?)")
    # Pad with empty space so that the surface closes where the object meets the cube.
    vertices, faces, _, _ = marching_cubes(np.pad(field, 1), LEVEL)
    ndc = (vertices - 1.0) * (2.0 / (resolution - 1)) - 1.0
    camera = framing_camera(*binary.shape, box)
    cropped = crop_camera(camera, box, model.config.image_size)
    mesh = trimesh.Trimesh(from_ndc(ndc, cropped, camera.distance), faces)
    if mesh.volume < 0:
        mesh.invert()
    return mesh, camera, binary, box


def tet_vertices(mesh: trimesh.Trimesh, quality: str = "fast",
                 cache_dir: Path | None = None) -> np.ndarray:
    """fTetWild's vertices (n, 3) of a surface with a `datagen supervise` preset, computed on
    the unit-sphere-normalized surface as supervision does, in the surface's frame; a failure
    is a ValueError. fTetWild is not deterministic: with `cache_dir` the result is kept there
    by the surface's content hash, so later calls on the same surface get the same points."""
    if quality not in PRESETS:
        raise ValueError(f"unknown tet quality {quality!r}; choose one of {sorted(PRESETS)}")
    normalized, center, scale = to_unit_sphere(mesh.vertices)
    with tempfile.TemporaryDirectory(prefix="popout-tets-") as scratch:
        try:
            tets = tetrahedralize(normalized, np.asarray(mesh.faces, dtype=np.int64),
                                  PRESETS[quality], Path(cache_dir or scratch))
        except InputError as exc:
            raise ValueError(f"fTetWild failed on the reconstructed surface: {exc}") from exc
    return tets.vertices * scale + center


def texture(model: ReconModel, image: np.ndarray, camera: Camera, points: np.ndarray, *,
            mask: np.ndarray | None = None) -> np.ndarray:
    """RGB in [0, 1] (n, 3) of the texture branch at world points seen by `camera` in `image`
    (any points: hidden parts too). The crop comes from the image's mask (alpha or `mask`),
    as in `reconstruct`; depth is taken relative to `camera.distance`, as in training."""
    features, box, _ = encode_image(model, image, mask)
    cropped = crop_camera(camera, box, model.config.image_size)
    ndc = to_ndc(np.asarray(points, dtype=np.float64), cropped, camera.distance)
    return np.clip(_run(model, features, ndc, "colours"), 0.0, 1.0)


def reconstruct(image: np.ndarray, mask: np.ndarray | None, model: ReconModel, *,
                resolution: int = 128, tet_quality: str = SHIPPED_TET_QUALITY,
                tet_cache: Path | None = None) -> Reconstruction:
    """Reconstruct the object of an (H, W, 3|4) uint8 image (the alpha channel or `mask` is
    the object): surface, tet-vertex point cloud with colours, camera and mask. `tet_cache`:
    see `tet_vertices`."""
    mesh, camera, binary, box = reconstruct_surface(image, mask, model, resolution=resolution)
    points = tet_vertices(mesh, tet_quality, tet_cache)
    colors = texture(model, image, camera, points, mask=mask)
    return Reconstruction(mesh, points, colors, camera, binary, box)
