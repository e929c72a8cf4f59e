"""The `render` stage: one mesh -> its views (each with its peeled depth layers, ray-cast on
the view's resized camera) and its reconstructor samples.

Every random draw of a mesh comes from `keyed_rng(seed, mesh bytes, salt)` with one salt per
concern (cameras, lights, render seeds, albedo, samples), and all of them happen before a back
end is chosen: the back end never changes the cameras, lights or samples of a seed.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import asdict, dataclass, field, fields
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from PIL import Image

from datagen.geometry.cameras import Camera
from datagen.geometry.errors import InputError
from datagen.geometry.meshes import is_watertight, load_mesh
from datagen.jobs.splits import item_split
from datagen.jobs.units import InputItem, Stage
from datagen.render.backends.base import (
    BACKENDS,
    RenderedView,
    RenderMesh,
    RenderSettings,
    make_backend,
)
from datagen.render.camera_sampling import CameraRanges, sample_cameras
from datagen.render.layers import LayerSettings, ViewLayers, view_layers
from datagen.render.lights import Environment, Light, LightRanges, sample_lights
from datagen.render.materials import AlbedoRanges, SurfaceMaterial, mesh_material
from datagen.render.samples import ReconSamples, SampleRanges, recon_samples
from schemas.conventions import keyed_rng, unit_sphere

STAGE = "render"
OUTPUTS = ("render", "recon_samples")


@dataclass(frozen=True)
class RenderJob:
    """Everything that decides a render stage's output; its dict is the hashed parameters."""

    seed: int = 0
    views: int = 12
    size: int = 512
    renderer: str = "pyrender"
    settings: RenderSettings = field(default_factory=RenderSettings)
    cameras: CameraRanges = field(default_factory=CameraRanges)
    lights: LightRanges = field(default_factory=LightRanges)
    albedo: AlbedoRanges = field(default_factory=AlbedoRanges)
    samples: SampleRanges = field(default_factory=SampleRanges)
    layers: LayerSettings = field(default_factory=LayerSettings)
    require_watertight: bool = False
    split_by: str = "auto"
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)

    def __post_init__(self) -> None:
        if self.renderer not in BACKENDS:
            raise ValueError(f"unknown renderer {self.renderer!r}; choose one of "
                             f"{sorted(BACKENDS)}")
        if self.views < 1 or not 8 <= self.size <= 4096:
            raise ValueError("need at least one view and an image size in [8, 4096]")
        if self.cameras.up != self.lights.up:
            raise ValueError("cameras and lights must share one up axis")

    def to_params(self) -> dict[str, Any]:
        """JSON-ready parameters; path-tracer settings only count for the path tracer."""
        params = asdict(self)
        if self.renderer != "mitsuba":
            params.pop("settings")
        return params

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> RenderJob:
        """Rebuild the job from `to_params` output (lists back to tuples)."""
        nested = {"settings": RenderSettings, "cameras": CameraRanges, "lights": LightRanges,
                  "albedo": AlbedoRanges, "samples": SampleRanges, "layers": LayerSettings}
        known = {f.name for f in fields(cls)}
        values = {}
        for name, value in params.items():
            if name not in known:
                continue
            if name in nested:
                value = nested[name](**{k: _tuples(v) for k, v in value.items()})
            values[name] = _tuples(value)
        return cls(**values)


def _tuples(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def render_stage(job: RenderJob, shard_size: int = 4) -> Stage:
    """The runner's stage for `job`: about `shard_size` meshes per shard of each kind."""
    return Stage(STAGE, OUTPUTS, job.to_params(), process_render, shard_size)


def png_bytes(pixels: np.ndarray) -> bytes:
    """Lossless PNG of an 8-bit greyscale (H, W) or RGB (H, W, 3) array."""
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue()


def encode_normals(normals: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 3) as 8-bit (n + 1) / 2; the zero vector becomes mid-grey."""
    scaled = normals + 1.0
    scaled *= 127.5
    return np.round(scaled, out=scaled).astype(np.uint8)


def side_by_side(layers: np.ndarray) -> np.ndarray:
    """(K, s, s[, 3]) layers as one (s, K * s[, 3]) image, layer k in columns k*s .. (k+1)*s."""
    return np.concatenate(list(layers), axis=1)


def _layer_columns(layers: ViewLayers) -> dict[str, Any]:
    return {
        "layer_count": layers.depth.shape[0],
        "layer_size": layers.depth.shape[1],
        "layer_K": layers.camera.K.ravel(),
        "layer_depth": layers.depth.ravel(),
        "layer_hits": np.minimum(layers.hits, 127).astype(np.int8).ravel(),
        "layer_albedo_png": png_bytes(side_by_side(layers.albedo)),
        "layer_normals_png": png_bytes(side_by_side(encode_normals(layers.normals))),
    }


def _identity(item: InputItem, job: RenderJob) -> dict[str, Any]:
    """The columns every row of a mesh shares."""
    group, split = item_split(item, job.split_by, job.seed, job.split_fractions)
    return {
        "mesh_id": str(Path(item.source).with_suffix("")),
        "source": item.source,
        "source_sha256": item.sha256,
        "group": group,
        "split": split,
        "subject": item.extra.get("subject"),
        "pose": item.extra.get("pose"),
        "topology": item.extra.get("topology"),
        "seed": job.seed,
    }


def _light_columns(lights: list[Light], environment: Environment) -> dict[str, Any]:
    return {
        "light_kind": [light.kind for light in lights],
        "light_colour": [light.colour.tolist() for light in lights],
        "light_irradiance": [light.irradiance for light in lights],
        "light_intensity": [light.intensity for light in lights],
        "light_direction": [light.direction.tolist() for light in lights],
        "light_position": [light.position.tolist() for light in lights],
        "light_size": [light.size for light in lights],
        "environment": environment.kind,
        "environment_sh": environment.sh.ravel(),
    }


def _camera_columns(camera: Camera, up: str) -> dict[str, Any]:
    return {
        "width": camera.width,
        "height": camera.height,
        "projection": camera.projection,
        "K": camera.K.ravel(),
        "world_to_camera": camera.world_to_camera.ravel(),
        "near": camera.near,
        "far": camera.far,
        "azimuth_deg": camera.azimuth_deg,
        "elevation_deg": camera.elevation_deg,
        "distance": camera.distance,
        "fill": camera.fill,
        "fov_deg": camera.fov_deg,
        "ortho_half_height": camera.half_height,
        "target": camera.target,
        "up_axis": up,
    }


def _view_row(identity: dict[str, Any], params_hash: str, view: int, render_seed: int,
              camera: Camera, lighting: tuple[list[Light], Environment], image: RenderedView,
              layers: ViewLayers, backend: str, detail: str, material: SurfaceMaterial,
              up: str) -> dict[str, Any]:
    digest = f"{identity['source_sha256']}\0{params_hash}\0{view}".encode()
    return {
        "sample_id": hashlib.sha256(digest).hexdigest()[:32],
        **identity,
        "view": view,
        "render_seed": render_seed,
        "renderer": backend,
        "renderer_detail": detail,
        "material": material.kind,
        "image_png": png_bytes(image.rgb),
        "mask_png": png_bytes(image.alpha),
        "depth": image.depth.ravel(),
        "normals_png": png_bytes(encode_normals(image.normals)),
        **_camera_columns(camera, up),
        **_light_columns(*lighting),
        **_layer_columns(layers),
    }


def _samples_row(identity: dict[str, Any], params_hash: str, samples: ReconSamples,
                 material: SurfaceMaterial, watertight: bool, center: np.ndarray, radius: float,
                 job: RenderJob) -> dict[str, Any]:
    digest = f"{identity['source_sha256']}\0{params_hash}".encode()
    return {
        "sample_id": hashlib.sha256(digest).hexdigest()[:32],
        **identity,
        "material": material.kind,
        "watertight": watertight,
        "center": center,
        "radius": radius,
        "n_query": len(samples.query_points),
        "query_points": samples.query_points.astype(np.float32),
        "query_kind": samples.kind,
        "winding": samples.winding.astype(np.float32),
        "occupancy": samples.occupancy.astype(np.int8),
        "n_surface": len(samples.surface_points),
        "surface_points": samples.surface_points.astype(np.float32),
        "surface_normals": samples.surface_normals.astype(np.float32),
        "surface_rgb": samples.surface_rgb.astype(np.float32),
        "sample_params": json.dumps(asdict(job.samples), sort_keys=True),
    }


@cache
def _garments(topology: str) -> np.ndarray:
    """Per-vertex body region of an anny topology with sides merged (arm, leg, torso, other):
    one random colour each reads as skin, sleeves, shirt and trousers."""
    from datagen.characters.model import part_labels

    return np.array([name.split(".")[0] for name in part_labels(topology)])


def body_parts(item: InputItem, mesh: trimesh.Trimesh) -> np.ndarray | None:
    """Body-region labels for a `datagen characters` mesh, else None."""
    topology = item.extra.get("topology")
    if not topology:
        return None
    from datagen.characters.model import SUPPORTED_TOPOLOGIES

    if topology not in SUPPORTED_TOPOLOGIES:
        return None
    labels = _garments(topology)
    return labels if len(labels) == len(mesh.vertices) else None


def process_render(item: InputItem, params: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Render one mesh's views and draw its reconstructor samples (the stage function)."""
    job = RenderJob.from_params(params)
    mesh = load_mesh(item.path)
    watertight = is_watertight(mesh)
    if job.require_watertight and not watertight:
        raise InputError("check", "the surface is not watertight (open or non-manifold edges) "
                         "and --require-watertight is set")
    center, radius = unit_sphere(np.asarray(mesh.vertices, dtype=np.float64))
    cameras = sample_cameras(keyed_rng(job.seed, item.sha256, "cameras"), center, radius,
                             job.views, job.size, job.size, job.cameras)
    light_rng = keyed_rng(job.seed, item.sha256, "lights")
    lighting = [sample_lights(light_rng, center, radius, camera, job.lights)
                for camera in cameras]
    render_seeds = keyed_rng(job.seed, item.sha256, "render").integers(0, 2**31 - 1, job.views)
    material = mesh_material(mesh, keyed_rng(job.seed, item.sha256, "albedo"), job.albedo,
                             body_parts(item, mesh))
    render_mesh = RenderMesh.from_trimesh(mesh, material)
    samples = recon_samples(mesh, render_mesh.normals, material, radius,
                            keyed_rng(job.seed, item.sha256, "samples"), job.samples)
    identity = _identity(item, job)
    backend = make_backend(job.renderer, job.settings)
    backend.load(render_mesh)
    detail = backend.describe()
    views = []
    for view, (camera, (lights, environment), seed) in enumerate(
            zip(cameras, lighting, render_seeds.tolist(), strict=True)):
        image = backend.render(camera, lights, environment, seed)
        layers = view_layers(render_mesh, camera, job.layers)
        views.append(_view_row(identity, params["params_hash"], view, seed, camera,
                               (lights, environment), image, layers, backend.name, detail,
                               material, job.cameras.up))
    row = _samples_row(identity, params["params_hash"], samples, material, watertight, center,
                       radius, job)
    return {"render": views, "recon_samples": [row]}
