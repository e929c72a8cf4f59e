"""Render throughput per back end on an anny body at 512 x 512, and Parquet bytes per view.

Prints, for each back end: images per second of the back end alone (cameras and lights drawn
as the stage draws them) and of the whole stage per view (PNG encoding, rows, samples), next
to a reference measured in the same run on the same mesh: one bare pyrender flat pass for the
rasterizer, one bare Mitsuba path-traced render (no AOVs, one light) for the path tracer.
The machine is shared, so the ratios are the figures to compare across runs.

Targets: raster >= 20 img/s; path traced at 16 spp <= 1 s per image.

    .venv/bin/python tests/benchmarks/bench_render.py [--views 24] [--size 512]
        [--backends pyrender mitsuba]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from datagen.characters.writer import write_characters
from datagen.geometry.meshes import load_mesh
from datagen.jobs.runner import hash_file, write_shard
from datagen.jobs.units import InputItem
from datagen.render.backends.base import RenderMesh, RenderSettings, make_backend
from datagen.render.camera_sampling import CameraRanges, sample_cameras
from datagen.render.lights import LightRanges, sample_lights
from datagen.render.materials import AlbedoRanges, mesh_material
from datagen.render.stage import RenderJob, process_render, render_stage
from schemas.conventions import unit_sphere

# Reference renderers are kept: deleting one terminates the EGL display, and with it the
# context of every renderer in the process.
REFERENCE_RENDERERS: list = []


def body(folder: Path) -> Path:
    """One anny body (topology anny-noeyes-notongue) written by the characters stage."""
    write_characters(folder, 1, 1, seed=0, progress=False)
    return next(folder.rglob("*.ply"))


def timed(function, repeats: int) -> float:
    """Seconds per call, after one untimed warm-up call."""
    function()
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats


def pyrender_reference(mesh: RenderMesh, size: int, repeats: int) -> float:
    """One bare unlit pyrender pass of the mesh (flat vertex colours, both faces, colour and
    depth read back): the floor the rasterizer paid per pass before it drew with its own
    shaders, and the reference its figures are given against."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.infty = np.inf  # pyrender 0.1.45 still uses np.infty, which NumPy 2 removed
    import pyrender

    camera = sample_cameras(np.random.default_rng(0), *unit_sphere(mesh.vertices), 1, size,
                            size, CameraRanges(projection="perspective"))[0]
    (fx, _, cx), (_, fy, cy), _ = camera.K
    primitive = pyrender.Primitive(
        positions=mesh.vertices.astype(np.float32), indices=mesh.faces.astype(np.uint32),
        color_0=mesh.material.vertex_colors.astype(np.float32),
        material=pyrender.MetallicRoughnessMaterial(doubleSided=True))
    scene = pyrender.Scene()
    scene.add(pyrender.Mesh([primitive]))
    scene.add(pyrender.IntrinsicsCamera(fx, fy, cx + 0.5, cy + 0.5, camera.near, camera.far),
              pose=camera.camera_to_world @ np.diag([1.0, -1.0, -1.0, 1.0]))
    renderer = pyrender.OffscreenRenderer(size, size)
    REFERENCE_RENDERERS.append(renderer)
    flags = (pyrender.RenderFlags.FLAT | pyrender.RenderFlags.RGBA
             | pyrender.RenderFlags.SKIP_CULL_FACES)
    return timed(lambda: renderer.render(scene, flags), repeats)


def mitsuba_reference(mesh: RenderMesh, size: int, spp: int, repeats: int) -> float:
    """One bare Mitsuba path-traced render of the mesh: colour only, one directional light."""
    import mitsuba as mi

    from datagen.render.backends import pathtrace

    mi.set_variant(pathtrace.select_variant())
    center, radius = unit_sphere(mesh.vertices)
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 4, "hide_emitters": True},
        "sensor": {"type": "perspective", "fov": 45.0,
                   "to_world": mi.ScalarTransform4f().look_at(
                       origin=[float(x) for x in center + [0.0, -3.0 * radius, 0.0]],
                       target=[float(x) for x in center], up=[0.0, 0.0, 1.0]),
                   "film": {"type": "hdrfilm", "width": size, "height": size},
                   "sampler": {"type": "multijitter", "sample_count": spp}},
        "mesh": pathtrace._shape(mesh),
        "sun": {"type": "directional", "direction": [0.3, 1.0, -0.5]},
    })
    return timed(lambda: np.array(mi.render(scene)), repeats)


def backend_seconds(name: str, mesh: RenderMesh, size: int, views: int, spp: int) -> float:
    """Seconds per view of the back end alone over stage-like random cameras and lights."""
    center, radius = unit_sphere(mesh.vertices)
    rng = np.random.default_rng(1)
    cameras = sample_cameras(rng, center, radius, views, size, size, CameraRanges())
    lighting = [sample_lights(rng, center, radius, c, LightRanges()) for c in cameras]
    backend = make_backend(name, RenderSettings(spp=spp))
    backend.load(mesh)
    for projection in ("perspective", "orthographic"):  # compile or warm both camera kinds
        first = next(c for c in cameras if c.projection == projection)
        backend.render(first, *lighting[cameras.index(first)], seed=0)
    start = time.perf_counter()
    for seed, (camera, (lights, environment)) in enumerate(zip(cameras, lighting, strict=True)):
        backend.render(camera, lights, environment, seed)
    return (time.perf_counter() - start) / views


def stage_figures(path: Path, name: str, size: int, views: int, spp: int,
                  out: Path) -> tuple[float, float, float]:
    """Seconds per view of the whole stage, Parquet bytes per view, recon bytes per mesh."""
    job = RenderJob(views=views, size=size, renderer=name, settings=RenderSettings(spp=spp))
    stage = render_stage(job)
    item = InputItem(path.resolve(), path.name, hash_file(path))
    params = stage.call_params()
    process_render(item, params)
    start = time.perf_counter()
    produced = process_render(item, params)
    seconds = (time.perf_counter() - start) / views
    render_file = out / f"{name}-render.parquet"
    samples_file = out / f"{name}-samples.parquet"
    write_shard(produced["render"], "render", render_file, "bench")
    write_shard(produced["recon_samples"], "recon_samples", samples_file, "bench")
    return seconds, render_file.stat().st_size / views, samples_file.stat().st_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=24, help="timed views per back end")
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--backends", nargs="+", choices=("pyrender", "mitsuba"),
                        default=["pyrender", "mitsuba"], help="back ends to measure")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        path = body(scratch / "body")
        surface = load_mesh(path)
        mesh = RenderMesh.from_trimesh(surface, mesh_material(surface, np.random.default_rng(0),
                                                              AlbedoRanges()))
        print(f"anny body: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces; "
              f"{args.size}x{args.size}; load average {os.getloadavg()[0]:.2f} on "
              f"{os.cpu_count()} cores")
        references = {
            "pyrender": lambda: pyrender_reference(mesh, args.size, args.views),
            "mitsuba": lambda: mitsuba_reference(mesh, args.size, args.spp,
                                                 max(3, args.views // 4)),
        }
        targets = {"pyrender": "raster >= 20 img/s", "mitsuba": "<= 1 s per image"}
        counts = {"pyrender": args.views, "mitsuba": max(4, args.views // 3)}
        for name in args.backends:
            views, reference = counts[name], references[name]()
            alone = backend_seconds(name, mesh, args.size, views, args.spp)
            per_view, view_bytes, sample_bytes = stage_figures(path, name, args.size, views,
                                                               args.spp, scratch)
            met = alone <= 0.05 if name == "pyrender" else alone <= 1.0
            detail = make_backend(name, RenderSettings(spp=args.spp)).describe()
            print(f"\n{name}: {detail}")
            print(f"  back end alone : {1 / alone:6.2f} img/s ({alone * 1000:7.1f} ms/img), "
                  f"target {targets[name]}: {'met' if met else 'missed'}")
            print(f"  bare reference : {1 / reference:6.2f} img/s "
                  f"({reference * 1000:7.1f} ms); back end / reference = "
                  f"{alone / reference:.2f}x")
            print(f"  whole stage    : {1 / per_view:6.2f} views/s ({per_view * 1000:7.1f} ms/view,"
                  f" with PNG encoding and per-mesh samples)")
            print(f"  Parquet        : {view_bytes / 1024:7.1f} KiB per view (render shard, "
                  f"zstd); recon_samples {sample_bytes / 1024:7.1f} KiB per mesh")


if __name__ == "__main__":
    main()
