"""`datagen render` and `datagen preview`: the render stage's command lines.

Every option of the render job is declared once, in OPTIONS: per dataclass of the job, its
fields that are flags, with spelling and help (`schemas.options` reads types and defaults from
the fields, adds the flags and reads them back into a RenderJob). The tables live here, not as
field metadata, because the range dataclasses belong to the modules that draw from them.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from datagen.jobs.job_flags import add_job_options
from datagen.jobs.mesh_command import run_mesh_stage
from datagen.render.backends.base import BACKENDS, RenderSettings
from datagen.render.camera_sampling import PROJECTION_CHOICES, UP_AXES, CameraRanges
from datagen.render.layers import LayerSettings
from datagen.render.lights import ENVIRONMENT_CHOICES, LIGHT_KINDS, LightRanges
from datagen.render.materials import AlbedoRanges
from datagen.render.samples import UNIFORM_REGIONS, SampleRanges
from datagen.render.stage import RenderJob, render_stage
from schemas.engines import Engine
from schemas.options import Option, add_options, option_values
from schemas.storage import location

# The flags of `datagen render` by dataclass and field, in the order `--help` lists them. The
# up axis is one flag for cameras and lights (CameraRanges.up); the split options come from
# `add_job_options`, shared with `datagen supervise`.
OPTIONS: dict[type, dict[str, Option]] = {
    RenderJob: {
        "seed": Option("seed of every random draw"),
        "views": Option("views per mesh"),
        "size": Option("image width and height in pixels"),
        "renderer": Option("pyrender: rasterized, fast, no shadows; mitsuba: path traced, soft "
                           "shadows and interreflections", choices=sorted(BACKENDS)),
        "require_watertight": Option("fail open and non-manifold surfaces instead of labelling "
                                     "them by winding number"),
    },
    RenderSettings: {
        "spp": Option("mitsuba samples per pixel"),
        "max_depth": Option("mitsuba path length; 2 is direct light only"),
    },
    CameraRanges: {
        "projection": Option("camera model; mixed draws orthographic with --orthographic-share",
                             choices=PROJECTION_CHOICES),
        "orthographic_share": Option("share of orthographic views when mixed"),
        "elevation_deg": Option("camera elevation range in degrees", flag="--elevation"),
        "fov_deg": Option("perspective vertical field of view in degrees", flag="--fov"),
        "fill": Option("share of the image height the bounding sphere spans (sets distance or "
                       "zoom)"),
        "jitter": Option("look-at jitter, standard deviation in bounding radii"),
        "up": Option("world up axis (characters are z-up; glTF files are y-up)",
                     choices=sorted(UP_AXES)),
    },
    LightRanges: {
        "count": Option("number of lights per view", flag="--lights"),
        "kinds": Option("kinds to draw from", flag="--light-kinds", choices=LIGHT_KINDS,
                        shown_default="all"),
        "elevation_deg": Option("light elevation range in degrees", flag="--light-elevation"),
        "irradiance": Option("irradiance per light in W/m^2", flag="--light-irradiance"),
        "distance": Option("point and area light distance in bounding radii",
                           flag="--light-distance"),
        "area_size": Option("area light side in bounding radii"),
        "saturation": Option("largest colour saturation of a light", flag="--light-saturation"),
        "environment": Option("environment light: constant, order-2 spherical harmonics, or "
                              "either at random", choices=ENVIRONMENT_CHOICES),
        "ambient": Option("mean environment radiance"),
        "sh_variation": Option("strength of the SH environment's directional part relative to "
                               "its mean"),
    },
    AlbedoRanges: {
        "parts": Option("colour regions of a random albedo (meshes without texture or colours)",
                        flag="--albedo-parts"),
    },
    SampleRanges: {
        "query_points": Option("labelled query points"),
        "uniform_fraction": Option("share of them uniform in --uniform-region"),
        "sigmas": Option("near-surface Gaussian offsets in bounding radii, one equal share each"),
        "bbox_padding": Option("box padding as a share of its extent (--uniform-region bbox)"),
        "uniform_region": Option("where the uniform points lie: sphere, the cube about the "
                                 "bounding sphere (every depth the reconstructor queries); "
                                 "bbox, the padded bounding box", choices=UNIFORM_REGIONS),
        "surface_points": Option("coloured surface points"),
        "balanced": Option("PIFu's balance: keep half the query points inside, half outside, "
                           "from a pool four times larger", flag="--balance-occupancy"),
    },
    LayerSettings: {
        "count": Option("surface crossings kept per pixel ray (entry, exit, entry, ...)",
                        flag="--layers"),
        "size": Option("side of the depth-layer grid in pixels (the view resized)",
                       flag="--layer-size"),
    },
}
GROUPS = {
    CameraRanges: "cameras (azimuth is stratified over the full circle)",
    LightRanges: "lights (strengths are irradiance at the object centre)",
    SampleRanges: "reconstructor samples (per mesh)",
    LayerSettings: "peeled depth layers (per view)",
}


def job_from_args(args: argparse.Namespace) -> RenderJob:
    """The job a parsed `datagen render` command line describes."""

    def values(cls: type, **extra: Any) -> dict[str, Any]:
        return {**option_values(args, cls, specs=OPTIONS[cls]), **extra}

    return RenderJob(
        **values(RenderJob),
        settings=RenderSettings(**values(RenderSettings)),
        cameras=CameraRanges(**values(CameraRanges)),
        lights=LightRanges(**values(LightRanges, up=args.up)),
        albedo=AlbedoRanges(**values(AlbedoRanges)),
        samples=SampleRanges(**values(SampleRanges)),
        layers=LayerSettings(**values(LayerSettings)),
        split_by=args.split_by,
        split_fractions=tuple(args.split_fractions),
    )


def render_command(args: argparse.Namespace, engine: Engine | None = None) -> int:
    """`datagen render`: the stage over `--meshes`; returns the exit status."""
    return run_mesh_stage(render_stage(job_from_args(args), args.shard_size), args, engine)


def _preview_command(args: argparse.Namespace) -> int:
    from datagen.render.preview import contact_sheet

    shown = contact_sheet(args.data, args.out, meshes=args.meshes, views=args.views,
                          tile=args.tile)
    print(f"contact sheet of {shown} views: {args.out}")
    return 0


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
    parser.add_argument("--meshes", type=location, required=True,
                        help="folder (or pyarrow.fs URI) of mesh files")
    parser.add_argument("--out", type=location, required=True,
                        help="dataset folder or URI (DATA)")
    for cls, specs in OPTIONS.items():
        group = parser.add_argument_group(GROUPS[cls]) if cls in GROUPS else parser
        add_options(group, cls, specs=specs)
    add_job_options(parser, shard_size=4)
    parser.set_defaults(func=render_command)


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
