"""Benchmark of the engines: one small supervise workflow on the local pool and on Ray.

Prints, for 2 workers each: the wall time of the same supervise job (fresh tet caches, the fast
preset, one mesh per unit) on `--engine local` and `--engine ray`; Ray's fixed start-up cost
(`ray.init` of a local 2-CPU cluster and one task's round trip); the per-unit overhead of a Ray
task (no-op units through the runner) and of the whole run beyond start-up, each as a share of
a unit's measured work (goal: under 5%); and a paper-scale estimate: 2.5k shapes on N workers
from the measured per-shape cost.

    .venv/bin/python tests/benchmarks/bench_engines.py [--meshes DIR] [--shapes 8] [--ray-first]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, (str(REPO),
                                                         os.environ.get("PYTHONPATH"))))

import ray  # noqa: E402
import trimesh  # noqa: E402

from datagen.geometry.tetwild import PRESETS  # noqa: E402
from datagen.jobs.runner import run_stage  # noqa: E402
from datagen.jobs.sources import find_meshes  # noqa: E402
from datagen.jobs.units import InputItem, Stage  # noqa: E402
from datagen.supervise.stage import supervise_item, supervision_stage  # noqa: E402
from schemas.engines import Engine, LocalEngine  # noqa: E402
from tests.fixtures.meshes import write_good_meshes  # noqa: E402
from tests.workflows.stages import text_inputs, text_stage  # noqa: E402
from workflows.ray_engine import RayEngine  # noqa: E402

PAPER_SHAPES = 2500
WORKERS = 2


def timed_supervise(item: InputItem, params: dict[str, Any]) -> dict[str, list]:
    """`supervise_item`, recording its wall time in the run's timing folder."""
    start = time.perf_counter()
    rows = supervise_item(item, params)
    seconds = time.perf_counter() - start
    (Path(params["timing_dir"]) / f"{item.sha256}.txt").write_text(repr(seconds))
    return rows


def bench_meshes(folder: Path, shapes: int) -> Path:
    """The fixture shapes, then rotated copies of them (new content, new tet meshes)."""
    write_good_meshes(folder / "base")
    base = sorted((folder / "base").iterdir())
    out = folder / "meshes"
    out.mkdir()
    rng = np.random.default_rng(0)
    for i in range(shapes):
        mesh = trimesh.load(base[i % len(base)], force="mesh")
        if i >= len(base):
            mesh.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
        mesh.export(out / f"shape-{i:02d}.ply")
    return out


def run_supervise(engine: Engine, meshes: Path, out: Path, quality: str) -> tuple[float, list]:
    """Wall time of one supervise job and each unit's work in seconds."""
    items, _ = find_meshes(meshes, "supervision")
    base = supervision_stage(tet=PRESETS[quality], shard_size=1, cache_dir=out / "cache",
                             threads=1)
    timing = out / "timing"
    timing.mkdir(parents=True)
    stage = Stage(base.name, base.outputs, base.params, timed_supervise, base.shard_size,
                  {**base.runtime, "timing_dir": str(timing)})
    start = time.perf_counter()
    summary = run_stage(stage, items, out, engine=engine, progress=False)
    wall = time.perf_counter() - start
    assert summary.ok, summary.failures
    return wall, [float(p.read_text()) for p in sorted(timing.iterdir())]


def noop_overhead(engine: Engine, root: Path, units: int) -> float:
    """Seconds of slot time per no-op unit (plan, task, shard write, manifest) on `engine`."""
    items = text_inputs(root / "inputs", units)
    start = time.perf_counter()
    run_stage(text_stage(), items, root / "out", engine=engine, progress=False)
    return (time.perf_counter() - start) * WORKERS / units


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", type=Path, default=None,
                        help="mesh folder (default: fixture shapes and rotated copies)")
    parser.add_argument("--shapes", type=int, default=8, help="fixture shapes (no --meshes)")
    parser.add_argument("--quality", choices=sorted(PRESETS), default="fast")
    parser.add_argument("--noop-units", type=int, default=40)
    parser.add_argument("--ray-first", action="store_true",
                        help="run the Ray job before the local one (to see the order's effect "
                        "on a loaded machine)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-engines-"))
    try:
        meshes = args.meshes or bench_meshes(root, args.shapes)
        if not args.ray_first:
            local_wall, local_work = run_supervise(LocalEngine(WORKERS), meshes, root / "local",
                                                   args.quality)
        start = time.perf_counter()
        ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False)
        ray.get(ray.remote(lambda: None).remote())
        startup = time.perf_counter() - start
        ray_wall, ray_work = run_supervise(RayEngine(), meshes, root / "ray", args.quality)
        noop_ray = noop_overhead(RayEngine(), root / "noop-ray", args.noop_units)
        ray.shutdown()
        if args.ray_first:
            local_wall, local_work = run_supervise(LocalEngine(WORKERS), meshes, root / "local",
                                                   args.quality)
        noop_local = noop_overhead(LocalEngine(WORKERS), root / "noop-local", args.noop_units)
        report(len(local_work), args.quality, local_wall, local_work, startup, ray_wall,
               ray_work, noop_ray, noop_local)
    finally:
        shutil.rmtree(root, ignore_errors=True)


def report(units: int, quality: str, local_wall: float, local_work: list[float], startup: float,
           ray_wall: float, ray_work: list[float], noop_ray: float, noop_local: float) -> None:
    """Print the figures."""
    work = statistics.mean(local_work + ray_work)
    # slot time a run spent beyond its units' work, per unit
    beyond = {name: (wall * WORKERS - sum(unit_work)) / units for name, wall, unit_work in
              (("local", local_wall, local_work), ("ray", ray_wall, ray_work))}
    print(f"supervise --quality {quality}, {units} shapes, one per unit, {WORKERS} workers, "
          "fresh tet caches, one fTetWild thread per unit")
    print(f"  mean work per unit (measured in the worker): {work:.2f} s "
          f"(local {statistics.mean(local_work):.2f}, ray {statistics.mean(ray_work):.2f})")
    print(f"  wall: local pool {local_wall:.1f} s, ray {ray_wall:.1f} s after a "
          f"{startup:.1f} s start-up ({startup + ray_wall:.1f} s in all)")
    for name, seconds in beyond.items():
        print(f"  {name}: slot time beyond the units' work {seconds:.2f} s per unit "
              f"({seconds / work:.1%} of a unit; includes idle slots at the end)")
    print(f"  no-op units: {noop_ray * 1e3:.0f} ms of slot time per unit on ray, "
          f"{noop_local * 1e3:.0f} ms on the local pool; ray's is {noop_ray / work:.2%} of a "
          f"unit's work (goal < 5%)")
    per_shape = work + noop_ray
    print(f"paper scale: {PAPER_SHAPES} shapes at the measured {per_shape:.2f} s each "
          "(work + ray's per-unit overhead) plus one start-up")
    for workers in (2, 16, 64, 256):
        hours = (startup + PAPER_SHAPES * per_shape / workers) / 3600
        print(f"  {workers:4d} workers: {hours:6.2f} h")


if __name__ == "__main__":
    main()
