"""`datagen render` and `datagen preview`: the render stage's command lines."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from datagen.geometry.meshes import MESH_EXTENSIONS
from datagen.jobs.options import add_job_options
from datagen.jobs.runner import RunSummary, run_stage
from datagen.jobs.sources import find_meshes
from datagen.render.backends.base import BACKENDS, RenderSettings
from datagen.render.cameras import UP_AXES, CameraRanges
from datagen.render.lights import LIGHT_KINDS, LightRanges
from datagen.render.materials import AlbedoRanges
from datagen.render.samples import SampleRanges
from datagen.render.stage import OUTPUTS, STAGE, RenderJob, render_stage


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
