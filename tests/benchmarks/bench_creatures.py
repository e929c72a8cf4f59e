"""Benchmark of the creature families: per family, seconds to make one instance (rest mesh once,
then its poses) and per mesh, vertex counts, the share of touching poses, and fTetWild seconds
and tet vertices on pose-01 of the first instances (the supervise stage's tetrahedralizer).

    .venv/bin/python tests/benchmarks/bench_creatures.py [--instances 4] [--poses 4]
        [--tets 1] [--quality fast] [--threads 0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from datagen.creatures.instance import make_instance
from datagen.creatures.registry import FAMILIES
from datagen.geometry.tetwild import PRESETS, tetrahedralize
from schemas.conventions import TOUCH_DISTANCE, to_unit_sphere


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=4)
    parser.add_argument("--poses", type=int, default=4)
    parser.add_argument("--tets", type=int, default=1, help="instances tetrahedralized")
    parser.add_argument("--quality", choices=sorted(PRESETS), default="fast")
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'family':14} {'s/instance':>10} {'s/mesh':>7} {'vertices':>15} {'touching':>8} "
          f"{'tet s':>7} {'tet verts':>9}")
    for name, family in FAMILIES.items():
        seconds, vertices, touching, tet_seconds, tet_vertices = [], [], 0, [], []
        for i in range(args.instances):
            start = time.perf_counter()
            instance = make_instance(family, i, args.poses, args.seed)
            seconds.append(time.perf_counter() - start)
            vertices.append(len(instance.rest.vertices))
            touching += sum(1 for p in instance.poses[1:]
                            if p.gaps and min(p.gaps.values()) < TOUCH_DISTANCE)
            if i < args.tets:
                points, _, _ = to_unit_sphere(instance.poses[min(1, args.poses - 1)].vertices)
                with tempfile.TemporaryDirectory() as scratch:
                    tet = tetrahedralize(points, instance.rest.faces, PRESETS[args.quality],
                                         Path(scratch), timeout=600.0, threads=args.threads)
                tet_seconds.append(tet.seconds)
                tet_vertices.append(len(tet.vertices))
        drawn = args.instances * max(args.poses - 1, 1)
        print(f"{name:14} {np.mean(seconds):10.2f} {np.mean(seconds) / args.poses:7.2f} "
              f"{min(vertices):>7}-{max(vertices):<7} {touching / drawn:8.0%} "
              f"{np.mean(tet_seconds) if tet_seconds else float('nan'):7.1f} "
              f"{int(np.mean(tet_vertices)) if tet_vertices else 0:9}", flush=True)


if __name__ == "__main__":
    main()
