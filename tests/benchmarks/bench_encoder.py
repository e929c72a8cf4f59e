"""Cost of the encoder's neighbour search against one encoder forward pass, by cloud size.

For each size, random points in the unit ball go through (a) `plan_levels`, the geometry the
network needs (kNN and farthest point sampling on every level, split into those two parts), and
(b) one full forward pass of the "small" preset's encoder (plan included; eval mode, no grad).
Prints seconds (best of --repeats), peak memory and the plan/forward time ratio.

    python tests/benchmarks/bench_encoder.py [--sizes 2000 8000 20000] [--threads 1]

Memory: tracemalloc does not see torch's allocations, and torch.profiler's memory view misses
what numpy and native libraries (a KD-tree) allocate, so each (size, measurement) runs in a
fresh child process and reports its peak resident set (`resource.getrusage` ru_maxrss) and
that peak minus the resident set just before the measured call ("extra"), which is the memory
the call itself needed on top of the interpreter, torch, the model and the points.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipelines.laplacian import pointtransformer  # noqa: E402
from pipelines.laplacian.network import LaplacianNet  # noqa: E402
from pipelines.training.presets import preset  # noqa: E402


def unit_ball(n: int, seed: int = 0) -> torch.Tensor:
    """n float32 points uniformly distributed in the unit ball."""
    g = torch.Generator().manual_seed(seed)
    direction = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=1)
    return direction * torch.rand(n, 1, generator=g) ** (1.0 / 3.0)


def _rss_mb() -> float:
    """The current resident set of this process in MB (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _timed(fn: Callable[..., Any], spent: list[float]) -> Callable[..., Any]:
    """fn, adding the seconds each call takes to spent[0]."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - start

    return wrapper


def measure(mode: str, n: int, threads: int, repeats: int) -> dict[str, float]:
    """Run in a child: best seconds (and its kNN / sampling split) and memory of one mode."""
    torch.set_num_threads(threads)
    config = preset("small")[0]
    points, offsets = unit_ball(n), torch.tensor([0, n])
    model = LaplacianNet(config).encoder.eval()
    knn_s, fps_s = [0.0], [0.0]
    pointtransformer.knn = _timed(pointtransformer.knn, knn_s)
    pointtransformer.farthest_point_sampling = _timed(
        pointtransformer.farthest_point_sampling, fps_s)
    base = _rss_mb()
    best: dict[str, float] = {"seconds": float("inf")}
    with torch.no_grad():
        for _ in range(repeats):
            knn_s[0] = fps_s[0] = 0.0
            start = time.perf_counter()
            if mode == "plan":
                model.plan(points, offsets)
            else:
                model(points, offsets)
            seconds = time.perf_counter() - start
            if seconds < best["seconds"]:
                best = {"seconds": seconds, "knn": knn_s[0], "fps": fps_s[0]}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KB on Linux
    return {**best, "peak_mb": peak, "extra_mb": max(0.0, peak - base)}


def in_child(mode: str, n: int, threads: int, repeats: int) -> dict[str, float]:
    """`measure` in a fresh interpreter, so that its peak memory is its own."""
    out = subprocess.run(
        [sys.executable, __file__, "--child", mode, "--sizes", str(n), "--threads", str(threads),
         "--repeats", str(repeats)],
        check=True, capture_output=True, text=True, cwd=REPO)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    """Parse arguments and print the table (or, with --child, one JSON line)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 8000, 20000])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per measurement")
    parser.add_argument("--child", choices=["plan", "forward"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.sizes[0], args.threads, args.repeats)))
        return
    print(f"small preset encoder, {args.threads} thread(s), best of {args.repeats}; "
          "memory = peak RSS of a fresh process (extra = above RSS before the call)")
    head = (f"{'points':>7} | {'knn s':>7} {'fps s':>7} {'plan s':>7} {'plan MB':>15} | "
            f"{'forward s':>9} {'forward MB':>15} | {'plan/fwd':>8}")
    print(head)
    print("-" * len(head))
    for n in args.sizes:
        plan, forward = in_child("plan", n, args.threads, args.repeats), in_child(
            "forward", n, args.threads, args.repeats)
        print(f"{n:>7} | {plan['knn']:7.3f} {plan['fps']:7.3f} {plan['seconds']:7.3f} "
              f"{plan['peak_mb']:6.0f} (+{plan['extra_mb']:5.0f}) | {forward['seconds']:9.3f} "
              f"{forward['peak_mb']:6.0f} (+{forward['extra_mb']:5.0f}) | "
              f"{plan['seconds'] / forward['seconds']:8.2f}", flush=True)


if __name__ == "__main__":
    main()
