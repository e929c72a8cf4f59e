"""Throughput of training: the shard reader alone against the training step.

Prints shapes per second of the streaming reader (Parquet row groups to collated batches, no
model) and of the training step (encoder plan, forward, backward, optimizer) for the "paper"
and "small" presets, the step time per shape on this CPU, and the reader/step ratio, which must
be at least 10 for the reader never to hold training back. Both are measured in the same run on
the same shards, so the ratio holds on a shared, noisy machine.

    python tests/benchmarks/bench_train.py [--shards DATA/supervision] [--steps 3] [--threads 1]

Without --shards it builds the five small test shapes with `datagen supervise` in a temporary
folder (about 15 s).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipelines.data.stream import SupervisionStream  # noqa: E402
from pipelines.laplacian.losses import LossWeights, laplacian_loss  # noqa: E402
from pipelines.laplacian.network import LaplacianNet  # noqa: E402
from pipelines.training.presets import preset  # noqa: E402
from tests.fixtures.meshes import write_good_meshes  # noqa: E402


def make_shards(root: Path) -> Path:
    """Supervision shards of the test shapes, written by the real `datagen supervise`."""
    write_good_meshes(root / "meshes")
    subprocess.run([sys.executable, "-m", "datagen.cli", "supervise", "--meshes",
                    str(root / "meshes"), "--out", str(root / "data"), "--quality", "fast",
                    "--seed", "0", "--split-fractions", "1", "0", "0", "--quiet"],
                   check=True, cwd=REPO)
    return root / "data" / "supervision"


def reader_rate(stream: SupervisionStream, min_seconds: float = 2.0) -> float:
    """Shapes per second the stream delivers, over whole epochs for at least min_seconds."""
    shapes, epoch, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < min_seconds:
        stream.set_epoch(epoch)
        shapes += sum(batch.n_shapes for batch in stream)
        epoch += 1
    return shapes / (time.perf_counter() - start)


def step_rate(stream: SupervisionStream, model: LaplacianNet, steps: int) -> tuple[float, float]:
    """Shapes per second of full training steps, and the share of time spent planning."""
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    weights = LossWeights()
    batches = []
    while len(batches) < steps + 1:
        stream.set_epoch(len(batches))
        batches += list(stream)
    model.train()
    shapes, plan_time, total = 0, 0.0, 0.0
    for i, batch in enumerate(batches[: steps + 1]):
        start = time.perf_counter()
        levels = model.encoder.plan(batch.points, batch.offsets)
        planned = time.perf_counter()
        prediction = model(batch.points, batch.offsets, batch.rows, batch.partners, levels)
        terms = laplacian_loss(prediction, batch.L, batch.W, batch.inv_mass, weights,
                               batch.offsets)
        optimizer.zero_grad()
        terms["loss"].backward()
        optimizer.step()
        if i:  # the first step warms up allocators and kernels
            total += time.perf_counter() - start
            plan_time += planned - start
            shapes += batch.n_shapes
    return shapes / total, plan_time / total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shards", type=Path, help="DATA/supervision (default: build one)")
    parser.add_argument("--steps", type=int, default=3, help="timed steps per preset")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as scratch:
        shards = args.shards or make_shards(Path(scratch))
        print(f"shards: {shards}   torch threads: {torch.get_num_threads()}")
        worst = float("inf")
        for name in ("paper", "small"):
            model_config, fit = preset(name)
            stream = SupervisionStream(shards, "train", fit.batch_size, seed=0,
                                       pair_rows=fit.pair_rows)
            read = reader_rate(stream)
            torch.manual_seed(0)
            step, plan_share = step_rate(stream, LaplacianNet(model_config), args.steps)
            worst = min(worst, read / step)
            print(f"{name:>5}: batch {fit.batch_size}, pair rows {fit.pair_rows or 'all'}: "
                  f"reader {read:8.1f} shapes/s | step {step:6.2f} shapes/s = "
                  f"{1000 / step:7.0f} ms/shape (plan {100 * plan_share:.0f}%) | "
                  f"reader/step {read / step:6.0f}x")
        verdict = "OK" if worst >= 10 else "TOO SLOW"
        print(f"reader is at least {worst:.0f}x faster than the step: {verdict} (needs 10x)")
        return 0 if worst >= 10 else 1


if __name__ == "__main__":
    sys.exit(main())
