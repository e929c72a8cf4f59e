"""Benchmark of the supervise stage on anny bodies.

Prints per-step wall time per mesh (load, normalize, tetrahedralize, operators, pairs, write),
the share of wall time spent outside the tetrahedralizer (target < 5%), and the KNN label step
against a re-implementation of the reference algorithm (per point a full distance row and a
Python sort, as the paper's public code does) on the same 4096 points (target >= 300x; ours is
the median of --repeats calls).

    .venv/bin/python tests/benchmarks/bench_supervise.py [--bodies 3] [--quality default]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import scipy.sparse as sp

REPO = Path(__file__).resolve().parents[2]
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / ".cache/anny"))
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".cache/warp"))

from datagen.characters.writer import write_characters  # noqa: E402
from datagen.geometry.meshes import load_mesh, normalize  # noqa: E402
from datagen.geometry.operators import check_operators, volume_operators  # noqa: E402
from datagen.geometry.pairs import pair_labels  # noqa: E402
from datagen.geometry.tetwild import PRESETS, tetrahedralize  # noqa: E402
from datagen.jobs.runner import hash_file, write_shard  # noqa: E402
from datagen.jobs.units import InputItem  # noqa: E402
from datagen.supervise.stage import supervise_item  # noqa: E402

STEPS = ("load", "normalize", "tetrahedralize", "operators", "pairs", "write")


def reference_labels(points: np.ndarray, L: sp.csr_matrix, k: int) -> tuple[list, list]:
    """The public code's way: per point a full distance row, a Python sort, a lookup per pair."""
    knn, labels = [], []
    rows = [dict(zip(L.indices[L.indptr[i]:L.indptr[i + 1]],
                     L.data[L.indptr[i]:L.indptr[i + 1]], strict=True)) for i in range(len(points))]
    for i in range(len(points)):
        distances = np.sqrt(((points - points[i]) ** 2).sum(axis=1)).tolist()
        order = sorted(range(len(points)), key=distances.__getitem__)
        neighbours = [j for j in order if j != i][:k]
        knn.append(neighbours)
        labels.append([rows[i].get(j, 0.0) for j in neighbours])
    return knn, labels


def time_steps(path: Path, cache: Path, quality: str, k: int) -> dict[str, float]:
    """Wall time of each step of the stage on one mesh, tetrahedralizing afresh."""
    times = {}
    start = time.perf_counter()
    surface = load_mesh(path)
    times["load"] = time.perf_counter() - start
    start = time.perf_counter()
    normalized, _, _ = normalize(surface)
    times["normalize"] = time.perf_counter() - start
    start = time.perf_counter()
    tet = tetrahedralize(np.asarray(normalized.vertices), np.asarray(normalized.faces),
                         PRESETS[quality], cache)
    times["tetrahedralize"] = time.perf_counter() - start
    start = time.perf_counter()
    ops = volume_operators(tet.vertices, tet.tets)
    check_operators(ops, tet.vertices, tet.tets)
    times["operators"] = time.perf_counter() - start
    start = time.perf_counter()
    pair_labels(tet.vertices, ops.L, k)
    times["pairs"] = time.perf_counter() - start
    item = InputItem(path, path.name, hash_file(path))
    params = {"k": k, "tet": asdict(PRESETS[quality]), "seed": 0, "split_by": "stem",
              "split_fractions": [0.8, 0.1, 0.1], "cache_dir": str(cache), "timeout": 600.0,
              "threads": 0, "params_hash": "bench"}
    rows = supervise_item(item, params)["supervision"]
    start = time.perf_counter()
    write_shard(rows, "supervision", cache.parent / "bench" / f"{path.stem}.parquet", "bench")
    times["write"] = time.perf_counter() - start
    times["n_tet_vertices"] = len(tet.vertices)
    return times


def report_steps(meshes: list[Path], cache: Path, quality: str, k: int) -> None:
    """Print per-step wall time per mesh and the share outside the tetrahedralizer."""
    per_mesh = [time_steps(path, cache, quality, k) for path in meshes]
    print(f"supervise on {len(meshes)} anny bodies, quality {quality}, k {k}")
    print(f"tet vertices per body: {[int(t['n_tet_vertices']) for t in per_mesh]}")
    for step in STEPS:
        values = [t[step] for t in per_mesh]
        print(f"  {step:15s} {np.mean(values) * 1000:10.1f} ms per mesh")
    total = sum(t[s] for t in per_mesh for s in STEPS)
    outside = total - sum(t["tetrahedralize"] for t in per_mesh)
    print(f"share of wall time outside the tetrahedralizer: {outside / total:.2%} "
          "(target < 5%)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", type=int, default=2)
    parser.add_argument("--quality", default="default", choices=sorted(PRESETS))
    parser.add_argument("--k", type=int, default=32)
    parser.add_argument("--points", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=5,
                        help="calls of ours in the label step; the median is compared")
    parser.add_argument("--labels-only", action="store_true",
                        help="skip the per-step timing; only the label step vs the reference")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        write_characters(root / "meshes", max(1, args.bodies), 1, seed=0, progress=False)
        meshes = sorted((root / "meshes").rglob("*.ply"))
        if not args.labels_only:
            report_steps(meshes, root / "cache", args.quality, args.k)

        body = load_mesh(meshes[0])
        normalized, _, _ = normalize(body)
        tet = tetrahedralize(np.asarray(normalized.vertices), np.asarray(normalized.faces),
                             PRESETS["fine"], root / "cache")
        ops = volume_operators(tet.vertices, tet.tets)
        pick = np.random.default_rng(0).choice(len(tet.vertices),
                                               min(args.points, len(tet.vertices)), replace=False)
        pick.sort()
        points, L = tet.vertices[pick], ops.L[pick][:, pick].tocsr()
        # A single call of ours lasts tens of milliseconds, so one moment of load from another
        # process on a shared machine can double it, while the reference's seconds average
        # the load out: take the median of several calls (the first is printed too).
        runs = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            ours = pair_labels(points, L, args.k)
            runs.append(time.perf_counter() - start)
        ours_s = float(np.median(runs))
        start = time.perf_counter()
        ref_knn, ref_labels = reference_labels(points, L, args.k)
        ref_s = time.perf_counter() - start
        same = np.array_equal(np.sort(ours.knn, axis=1), np.sort(np.array(ref_knn), axis=1))
        print(f"label step on {len(points)} points, k {args.k}: ours {ours_s * 1000:.1f} ms "
              f"(median of {len(runs)}; first call {runs[0] * 1000:.1f} ms), "
              f"reference {ref_s:.2f} s, ratio {ref_s / ours_s:.0f}x (target >= 300x); "
              f"same pairs: {same}, same labels: "
              f"{np.allclose(np.sort(ours.L, axis=1), np.sort(np.array(ref_labels), axis=1))}")


if __name__ == "__main__":
    main()
