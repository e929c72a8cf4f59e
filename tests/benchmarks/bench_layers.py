"""Peeled depth layers: the histogram of crossings per object pixel over render shards (what
K must cover), and the cost of ray casting one view with Open3D against trimesh's pure-NumPy
intersector (and Embree through trimesh, when embreex is installed).

    .venv/bin/python tests/benchmarks/bench_layers.py --shards DATA/render [CREATURES/render]
        [--size 256] [--repeat 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from datagen.geometry.cameras import Camera, look_at, orthographic_K  # noqa: E402
from datagen.geometry.raycast import peel, pixel_rays  # noqa: E402
from tests.fixtures.meshes import capsule_union  # noqa: E402


def hit_histogram(folder: Path) -> np.ndarray:
    """Counts of object pixels (at least one crossing) by crossings, over a folder's shards."""
    counts = np.zeros(128, dtype=np.int64)
    for shard in sorted(folder.glob("*.parquet")):
        column = pq.read_table(shard, columns=["layer_hits"]).column(0)
        hits = column.combine_chunks().values.to_numpy()
        counts += np.bincount(hits[hits > 0], minlength=128)[:128]
    return counts


def print_histogram(name: str, counts: np.ndarray) -> None:
    total = counts.sum()
    shares = ", ".join(f"{k}: {counts[k] / total:.4f}" for k in range(1, 9) if counts[k])
    print(f"{name}: {total} object pixels; share by crossings {shares}; more than 4: "
          f"{counts[5:].sum() / total:.4f}, more than 6: {counts[7:].sum() / total:.4f}")


def view_camera(mesh_vertices: np.ndarray, size: int) -> Camera:
    centre = (mesh_vertices.min(0) + mesh_vertices.max(0)) / 2
    radius = float(np.linalg.norm(mesh_vertices - centre, axis=1).max())
    eye = centre + np.array([0.0, -3.0 * radius, 0.0])
    return Camera("orthographic", size, size, orthographic_K(radius * 1.1, size, size),
                  look_at(eye, centre, np.array([0.0, 0.0, 1.0])), radius, 5 * radius, -90.0,
                  0.0, 3.0 * radius, 0.9, centre, half_height=radius * 1.1)


def time_casters(size: int, repeat: int) -> None:
    """Seconds per view of each ray caster on a body-sized mesh (an anny body when the
    characters stage can make one here, else the capsule cross subdivided)."""
    import trimesh

    try:
        import tempfile

        from datagen.characters.writer import write_characters
        from datagen.geometry import load_mesh
        with tempfile.TemporaryDirectory() as folder:
            write_characters(Path(folder), 1, 1, seed=0, progress=False)
            mesh = load_mesh(next(Path(folder).rglob("*.ply")))
    except Exception as exc:  # noqa: BLE001 - the benchmark falls back to a fixture mesh
        print(f"no anny body ({exc}); timing the capsule cross")
        mesh = capsule_union().subdivide().subdivide()
    camera = view_camera(np.asarray(mesh.vertices), size)
    print(f"mesh: {len(mesh.vertices)} vertices; view {size} x {size}")
    peel(mesh.vertices, mesh.faces, camera, 4)  # imports Open3D: once per worker, not timed
    start = time.perf_counter()
    for _ in range(repeat):
        peeled = peel(mesh.vertices, mesh.faces, camera, 4)
    open3d_s = (time.perf_counter() - start) / repeat
    print(f"Open3D RaycastingScene.list_intersections: {open3d_s:.3f} s per view, "
          f"{int((peeled.hits > 0).sum())} object pixels")
    origins, directions = pixel_rays(camera)
    for name, intersector in (("trimesh (NumPy)", "ray_triangle"), ("trimesh + Embree",
                                                                     "ray_pyembree")):
        try:
            module = __import__(f"trimesh.ray.{intersector}", fromlist=["RayMeshIntersector"])
            caster = module.RayMeshIntersector(mesh)
        except Exception as exc:  # noqa: BLE001 - an optional back end may be missing
            print(f"{name}: not available ({type(exc).__name__})")
            continue
        caster.intersects_location(origins[:1], directions[:1])  # builds its tree, not timed
        start = time.perf_counter()
        for _ in range(repeat):
            caster.intersects_location(origins, directions, multiple_hits=True)
        seconds = (time.perf_counter() - start) / repeat
        print(f"{name}: {seconds:.3f} s per view ({seconds / open3d_s:.1f}x Open3D)")
    del trimesh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shards", type=Path, nargs="*", default=[])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    for folder in args.shards:
        print_histogram(str(folder), hit_histogram(folder))
    time_casters(args.size, args.repeat)


if __name__ == "__main__":
    main()
