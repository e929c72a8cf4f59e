"""The `render` stage (one mesh -> its views and its reconstructor samples) and its commands.

Every random draw of a mesh comes from `keyed_rng(seed, mesh bytes, salt)` with one salt per
concern (cameras, lights, render seeds, albedo, samples), and all of them happen before a back
end is chosen: the back end never changes the cameras, lights or samples of a seed.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
from dataclasses import asdict, dataclass, field, fields
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from PIL import Image

from datagen.geometry.errors import InputError
from datagen.geometry.meshes import MESH_EXTENSIONS, is_watertight, load_mesh
from datagen.jobs.options import add_job_options
from datagen.jobs.runner import InputItem, RunSummary, Stage, run_stage
from datagen.jobs.sources import find_meshes
from datagen.jobs.splits import group_key
from datagen.render.backends.base import (
    BACKENDS,
    RenderedView,
    RenderMesh,
    RenderSettings,
    make_backend,
)
from datagen.render.cameras import UP_AXES, Camera, CameraRanges, sample_cameras
from datagen.render.lights import LIGHT_KINDS, Environment, Light, LightRanges, sample_lights
from datagen.render.materials import AlbedoRanges, SurfaceMaterial, mesh_material
from datagen.render.samples import ReconSamples, SampleRanges, recon_samples
from schemas.conventions import assign_split, keyed_rng, unit_sphere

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
                  "albedo": AlbedoRanges, "samples": SampleRanges}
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


def render_stage(job: RenderJob, batch_size: int = 4) -> Stage:
    """The runner's stage for `job`: `batch_size` meshes per shard of each kind."""
    return Stage(STAGE, OUTPUTS, job.to_params(), process_render, batch_size)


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


def decode_normals(pixels: np.ndarray) -> np.ndarray:
    """Inverse of `encode_normals` up to 8-bit rounding."""
    return pixels.astype(np.float32) / 127.5 - 1.0


def _identity(item: InputItem, job: RenderJob) -> dict[str, Any]:
    """The columns every row of a mesh shares."""
    group = group_key(item, job.split_by)
    return {
        "mesh_id": str(Path(item.source).with_suffix("")),
        "source": item.source,
        "source_sha256": item.sha256,
        "group": group,
        "split": assign_split(group, job.seed, job.split_fractions),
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
              backend: str, detail: str, material: SurfaceMaterial, up: str) -> dict[str, Any]:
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
        views.append(_view_row(identity, params["params_hash"], view, seed, camera,
                               (lights, environment), image, backend.name, detail, material,
                               job.cameras.up))
    row = _samples_row(identity, params["params_hash"], samples, material, watertight, center,
                       radius, job)
    return {"render": views, "recon_samples": [row]}


def job_from_args(args: argparse.Namespace) -> RenderJob:
    """The job a parsed `datagen render` command line describes."""
    return RenderJob(
        seed=args.seed,
        views=args.views,
        size=args.size,
        renderer=args.renderer,
        settings=RenderSettings(spp=args.spp, max_depth=args.max_depth),
        cameras=CameraRanges(projection=args.projection,
                             orthographic_share=args.orthographic_share,
                             elevation_deg=tuple(args.elevation), fov_deg=tuple(args.fov),
                             fill=tuple(args.fill), jitter=args.jitter, up=args.up),
        lights=LightRanges(count=tuple(args.lights), kinds=tuple(args.light_kinds),
                           elevation_deg=tuple(args.light_elevation),
                           irradiance=tuple(args.light_irradiance),
                           distance=tuple(args.light_distance), area_size=tuple(args.area_size),
                           saturation=args.light_saturation, environment=args.environment,
                           ambient=tuple(args.ambient), sh_variation=args.sh_variation,
                           up=args.up),
        albedo=AlbedoRanges(parts=tuple(args.albedo_parts)),
        samples=SampleRanges(query_points=args.query_points,
                             uniform_fraction=args.uniform_fraction, sigmas=tuple(args.sigmas),
                             bbox_padding=args.bbox_padding,
                             surface_points=args.surface_points),
        require_watertight=args.require_watertight,
        split_by=args.split_by,
        split_fractions=tuple(args.split_fractions),
    )


def _print_summary(summary: RunSummary, out: Path) -> None:
    from datagen.jobs.report import dataset_summary

    print(f"\n{summary.units} units: {summary.computed} computed, {summary.skipped} already "
          f"committed, in {summary.seconds:.1f} s; rows: {summary.rows}")
    for kind in OUTPUTS:
        if summary.rows.get(kind):
            print(dataset_summary(out, kind).split("\nfailures:")[0])
    if summary.failures:
        print(f"{len(summary.failures)} input(s) failed: see {out / 'failures.parquet'}")


def _render_command(args: argparse.Namespace) -> int:
    job = job_from_args(args)
    items, input_failures = find_meshes(args.meshes, STAGE)
    if not items and not input_failures:
        print(f"error: no mesh files ({', '.join(MESH_EXTENSIONS)}) under {args.meshes}",
              file=sys.stderr)
        return 2
    for failure in input_failures:
        print(f"FAILED {failure['source']} [{failure['step']}] {failure['message']}",
              file=sys.stderr)
    summary = run_stage(render_stage(job, args.shard_size), items, args.out,
                        workers=args.workers, progress=not args.quiet,
                        input_failures=input_failures, retry_failed=args.retry_failed,
                        inputs_root=str(args.meshes.resolve()))
    _print_summary(summary, args.out)
    return 0 if summary.ok else 1


def _preview_command(args: argparse.Namespace) -> int:
    from datagen.render.preview import contact_sheet

    shown = contact_sheet(args.data, args.out, meshes=args.meshes, views=args.views,
                          tile=args.tile)
    print(f"contact sheet of {shown} views: {args.out}")
    return 0


def _pair(parser: argparse.ArgumentParser, flag: str, default: tuple, text: str,
          kind: type = float) -> None:
    parser.add_argument(flag, type=kind, nargs=2, default=default, metavar=("LOW", "HIGH"),
                        help=f"{text} (default: {default[0]} {default[1]})")


def _add_camera_options(parser: argparse.ArgumentParser) -> None:
    cameras = CameraRanges()
    group = parser.add_argument_group("cameras (azimuth is stratified over the full circle)")
    group.add_argument("--projection", choices=("perspective", "orthographic", "mixed"),
                       default=cameras.projection,
                       help="camera model; mixed draws orthographic with --orthographic-share "
                       "(default: %(default)s)")
    group.add_argument("--orthographic-share", type=float, default=cameras.orthographic_share,
                       help="share of orthographic views when mixed (default: %(default)s)")
    _pair(group, "--elevation", cameras.elevation_deg, "camera elevation range in degrees")
    _pair(group, "--fov", cameras.fov_deg, "perspective vertical field of view in degrees")
    _pair(group, "--fill", cameras.fill,
          "share of the image height the bounding sphere spans (sets distance or zoom)")
    group.add_argument("--jitter", type=float, default=cameras.jitter,
                       help="look-at jitter, standard deviation in bounding radii "
                       "(default: %(default)s)")
    group.add_argument("--up", choices=sorted(UP_AXES), default=cameras.up,
                       help="world up axis (characters are z-up; glTF files are y-up) "
                       "(default: %(default)s)")


def _add_light_options(parser: argparse.ArgumentParser) -> None:
    lights = LightRanges()
    group = parser.add_argument_group("lights (strengths are irradiance at the object centre)")
    _pair(group, "--lights", lights.count, "number of lights per view", kind=int)
    group.add_argument("--light-kinds", nargs="+", choices=LIGHT_KINDS, default=lights.kinds,
                       help="kinds to draw from (default: all)")
    _pair(group, "--light-elevation", lights.elevation_deg, "light elevation range in degrees")
    _pair(group, "--light-irradiance", lights.irradiance, "irradiance per light in W/m^2")
    _pair(group, "--light-distance", lights.distance,
          "point and area light distance in bounding radii")
    _pair(group, "--area-size", lights.area_size, "area light side in bounding radii")
    group.add_argument("--light-saturation", type=float, default=lights.saturation,
                       help="largest colour saturation of a light (default: %(default)s)")
    group.add_argument("--environment", choices=("ambient", "sh", "mixed"),
                       default=lights.environment,
                       help="environment light: constant, order-2 spherical harmonics, or "
                       "either at random (default: %(default)s)")
    _pair(group, "--ambient", lights.ambient, "mean environment radiance")
    group.add_argument("--sh-variation", type=float, default=lights.sh_variation,
                       help="strength of the SH environment's directional part relative to "
                       "its mean (default: %(default)s)")


def _add_sample_options(parser: argparse.ArgumentParser) -> None:
    samples = SampleRanges()
    group = parser.add_argument_group("reconstructor samples (per mesh)")
    group.add_argument("--query-points", type=int, default=samples.query_points,
                       help="labelled query points (default: %(default)s)")
    group.add_argument("--uniform-fraction", type=float, default=samples.uniform_fraction,
                       help="share of them uniform in the bounding box (default: %(default)s)")
    group.add_argument("--sigmas", type=float, nargs="+", default=samples.sigmas,
                       help="near-surface Gaussian offsets in bounding radii, one equal share "
                       "each (default: 0.01 0.05)")
    group.add_argument("--bbox-padding", type=float, default=samples.bbox_padding,
                       help="box padding as a share of its extent (default: %(default)s)")
    group.add_argument("--surface-points", type=int, default=samples.surface_points,
                       help="coloured surface points (default: %(default)s)")


def _add_render(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "render",
        help="render meshes from random cameras and lights; write reconstructor samples",
        description="Render every mesh under --meshes from --views random cameras under random "
        "lights (RGB, coverage mask, depth, camera-frame normals, K, world-to-camera, light "
        "parameters) into DATA/render/part-NNNNN.parquet, and write labelled query points and "
        "coloured surface points into DATA/recon_samples/part-NNNNN.parquet. Every draw comes "
        "from --seed and the mesh's bytes, so both renderers see the same cameras and lights. "
        "Reruns skip committed shards.",
    )
    parser.add_argument("--meshes", type=Path, required=True, help="folder of mesh files")
    parser.add_argument("--out", type=Path, required=True, help="dataset folder (DATA)")
    parser.add_argument("--views", type=int, default=12, help="views per mesh (default: 12)")
    parser.add_argument("--size", type=int, default=512,
                        help="image width and height in pixels (default: 512)")
    parser.add_argument("--renderer", choices=sorted(BACKENDS), default="pyrender",
                        help="pyrender: rasterized, fast, no shadows; mitsuba: path traced, "
                        "soft shadows and interreflections (default: %(default)s)")
    parser.add_argument("--spp", type=int, default=16,
                        help="mitsuba samples per pixel (default: 16)")
    parser.add_argument("--max-depth", type=int, default=4,
                        help="mitsuba path length; 2 is direct light only (default: 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    _add_camera_options(parser)
    _add_light_options(parser)
    _pair(parser, "--albedo-parts", AlbedoRanges().parts,
          "colour regions of a random albedo (meshes without texture or colours)", kind=int)
    _add_sample_options(parser)
    parser.add_argument("--require-watertight", action="store_true",
                        help="fail open and non-manifold surfaces instead of labelling them by "
                        "winding number")
    add_job_options(parser, shard_size=4)
    parser.set_defaults(func=_render_command)


def _add_preview(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "preview", help="contact sheet of rendered views (RGB, mask, depth, normals)",
        description="Draw the first views of the first meshes of DATA's render shards side by "
        "side with their mask, depth and normals, to check the data by eye.")
    parser.add_argument("data", type=Path, help="dataset folder written by datagen render")
    parser.add_argument("--out", type=Path, required=True, help="PNG path of the sheet")
    parser.add_argument("--meshes", type=int, default=4, help="meshes to show (default: 4)")
    parser.add_argument("--views", type=int, default=3, help="views per mesh (default: 3)")
    parser.add_argument("--tile", type=int, default=160, help="panel size in pixels")
    parser.set_defaults(func=_preview_command)


def add_render_parsers(commands: argparse._SubParsersAction) -> None:
    """Register `datagen render` and `datagen preview` on the CLI's subparsers."""
    _add_render(commands)
    _add_preview(commands)
