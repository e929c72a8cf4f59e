"""Reconstructing the object of one image: the interface image deformation codes against.

The image is cropped to its mask exactly as training cropped renders, and seen through
`framing_camera`, the orthographic camera framed on the mask (the image needs no camera).
The layered model predicts peeled depth layers whose inside is meshed by marching cubes
(`layered_surface`); PIFu's occupancy is evaluated on a grid over the crop's normalized cube
[-1, 1]^3 (coarse to fine: the network runs at full resolution only near the coarse surface)
and meshed the same way. The surface is decimated, fTetWild fills it, and its vertices are
the point cloud: the distribution the Laplacian network was trained on. The front-most depth
at every mask pixel (`front_depth`) lets every pixel of the mask be a handle and lets image
deformation move the input's own pixels.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from datagen.geometry.cameras import Camera
from datagen.geometry.errors import InputError
from datagen.geometry.raycast import peel
from datagen.geometry.tetwild import PRESETS, tetrahedralize
from pipelines.reconstruction.checkpoints import load_recon_checkpoint, model_from_state
from pipelines.reconstruction.crop import (
    CropBox,
    crop_box,
    crop_camera,
    crop_image,
    framing_camera,
    from_ndc,
    object_mask,
    to_ndc,
)
from pipelines.reconstruction.data import network_input
from pipelines.reconstruction.layered_model import LayeredModel
from pipelines.reconstruction.layered_surface import (
    LayerSource,
    layer_point_colours,
    layered_surface,
    predict_layers,
)
from pipelines.reconstruction.model import ImageFeatures, ReconModel
from pipelines.shipped_models import SHIPPED_TET_QUALITY
from schemas.conventions import to_unit_sphere

LEVEL = 0.5
# The coarse grid has a quarter of the points per axis (at least MIN_COARSE); the network runs
# at full resolution only within one coarse cell of a coarse sign change.
COARSE_FACTOR, MIN_COARSE = 4, 16
CHUNK = 65536
# Triangles the surface is decimated to before fTetWild: the marching-cubes surface has ~100k,
# and fTetWild's time grows with them while its output (about 2-3k vertices) does not.
DECIMATED_FACES = 8000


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
    front_depth
        (H, W) z-depth in `camera` of the front-most surface at every pixel of `mask` (inf
        elsewhere): where a mask pixel's surface point lies.
    surface_colours
        RGB in [0, 1] (n, 3) at world points (n, 3) of the reconstruction, hidden parts too.
    """

    mesh: trimesh.Trimesh
    points: np.ndarray
    colors: np.ndarray
    camera: Camera
    mask: np.ndarray
    box: CropBox
    front_depth: np.ndarray
    surface_colours: Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Surface:
    """A reconstructed surface before points are drawn: the mesh (world frame of `camera`),
    the framing camera, the boolean mask, the crop and colours at world points."""

    mesh: trimesh.Trimesh
    camera: Camera
    mask: np.ndarray
    box: CropBox
    colours: Callable[[np.ndarray], np.ndarray]


def load_reconstructor(path: Path | str) -> ReconModel | LayeredModel:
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


def _pifu_surface(image: np.ndarray, mask: np.ndarray | None, model: ReconModel,
                  resolution: int) -> Surface:
    """PIFu's marching-cubes surface and its texture branch's colours."""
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
    return Surface(mesh, camera, binary, box,
                   lambda points: texture(model, image, camera, points, mask=mask))


def _layered_surface(image: np.ndarray, mask: np.ndarray | None,
                     model: LayeredModel | LayerSource) -> Surface:
    """The layers' marching-cubes surface and colours from the nearest layer pixel, its albedo
    scaled per channel to the input's brightness (albedo carries no shading)."""
    premultiplied, coverage = image_layers(image, mask)
    binary = coverage > 0.5
    box = crop_box(binary, model.config.crop_margin)
    pixels = network_input(premultiplied, coverage, box, model.config.image_size)
    if isinstance(model, LayeredModel):
        layers = predict_layers(model, pixels, coverage, box)
    else:
        layers = model.layers(pixels, coverage, box)
    camera = framing_camera(*binary.shape, box)
    cropped = crop_camera(camera, box, model.config.image_size)
    mesh = layered_surface(layers, cropped, camera.distance)
    points, albedo = layer_point_colours(layers, cropped, camera.distance)
    shown = crop_image(premultiplied / 255.0, box, layers.depth.shape[-1])
    front = layers.exists[0]
    gain = np.median(shown[front], axis=0) / np.maximum(np.median(layers.albedo[0][front],
                                                                  axis=0), 1e-3)
    colours = np.clip(albedo * np.clip(gain, 0.25, 4.0), 0.0, 1.0)
    tree = cKDTree(points)
    return Surface(mesh, camera, binary, box, lambda queries: colours[tree.query(queries)[1]])


Reconstructor = ReconModel | LayeredModel | LayerSource


def reconstruct_surface(image: np.ndarray, mask: np.ndarray | None, model: Reconstructor, *,
                        resolution: int = 128) -> Surface:
    """The reconstructed surface of an image's object (see `Surface`); ValueError when there
    is none. `resolution` is PIFu's grid (the layered models mesh their own output grid)."""
    if resolution < 8:
        raise ValueError("the grid resolution must be at least 8")
    if isinstance(model, ReconModel):
        return _pifu_surface(image, mask, model, resolution)
    return _layered_surface(image, mask, model)


def tet_vertices(mesh: trimesh.Trimesh, quality: str = "fast",
                 faces: int | None = DECIMATED_FACES, cache_dir: Path | None = None
                 ) -> np.ndarray:
    """fTetWild's vertices (n, 3) of a surface with a `datagen supervise` preset, computed on
    the unit-sphere-normalized surface as supervision does, in the surface's frame, after
    decimating it to about `faces` triangles (None: as it is); a failure is a ValueError.
    fTetWild is not deterministic: with `cache_dir` the result is kept there by the surface's
    content hash, so later calls on the same surface get the same points."""
    if quality not in PRESETS:
        raise ValueError(f"unknown tet quality {quality!r}; choose one of {sorted(PRESETS)}")
    if faces is not None and len(mesh.faces) > faces:
        mesh = decimate(mesh, faces)
    normalized, center, scale = to_unit_sphere(mesh.vertices)
    with tempfile.TemporaryDirectory(prefix="popout-tets-") as scratch:
        try:
            tets = tetrahedralize(normalized, np.asarray(mesh.faces, dtype=np.int64),
                                  PRESETS[quality], Path(cache_dir or scratch))
        except InputError as exc:
            raise ValueError(f"fTetWild failed on the reconstructed surface: {exc}") from exc
    return tets.vertices * scale + center


def decimate(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """The mesh simplified to about `faces` triangles by quadric edge collapse (Open3D)."""
    import open3d as o3d

    source = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                       o3d.utility.Vector3iVector(mesh.faces))
    simple = source.simplify_quadric_decimation(target_number_of_triangles=faces)
    return trimesh.Trimesh(np.asarray(simple.vertices), np.asarray(simple.triangles))


def front_depth(mesh: trimesh.Trimesh, camera: Camera, mask: np.ndarray) -> np.ndarray:
    """(H, W) z-depth of the mesh's front-most surface at every mask pixel (inf off the
    mask): ray-cast where the mesh covers the pixel, else the nearest covered pixel's."""
    first = peel(np.asarray(mesh.vertices), np.asarray(mesh.faces), camera, 1)
    if not first.valid.any():
        raise ValueError("the reconstructed surface covers no pixel of the image")
    depth = np.where(first.valid[0], first.depth[0].astype(np.float64), np.inf)
    _, (rows, columns) = ndimage.distance_transform_edt(~first.valid[0], return_indices=True)
    return np.where(mask, depth[rows, columns], np.inf)


def texture(model: ReconModel, image: np.ndarray, camera: Camera, points: np.ndarray, *,
            mask: np.ndarray | None = None) -> np.ndarray:
    """RGB in [0, 1] (n, 3) of PIFu's texture branch at world points seen by `camera` in
    `image` (any points: hidden parts too). The crop comes from the image's mask (alpha or
    `mask`), as in `reconstruct`; depth is taken relative to `camera.distance`, as in
    training."""
    features, box, _ = encode_image(model, image, mask)
    cropped = crop_camera(camera, box, model.config.image_size)
    ndc = to_ndc(np.asarray(points, dtype=np.float64), cropped, camera.distance)
    return np.clip(_run(model, features, ndc, "colours"), 0.0, 1.0)


def reconstruct(image: np.ndarray, mask: np.ndarray | None, model: Reconstructor, *,
                resolution: int = 128, tet_quality: str = SHIPPED_TET_QUALITY,
                tet_cache: Path | None = None) -> Reconstruction:
    """Reconstruct the object of an (H, W, 3|4) uint8 image (the alpha channel or `mask` is
    the object): surface, tet-vertex point cloud with colours, camera, mask and the front
    depth of every mask pixel. `tet_cache`: see `tet_vertices`."""
    surface = reconstruct_surface(image, mask, model, resolution=resolution)
    points = tet_vertices(surface.mesh, tet_quality, cache_dir=tet_cache)
    return Reconstruction(surface.mesh, points, surface.colours(points), surface.camera,
                          surface.mask, surface.box,
                          front_depth(surface.mesh, surface.camera, surface.mask),
                          surface.colours)
