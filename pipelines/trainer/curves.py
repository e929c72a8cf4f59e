"""Training curves of one or more runs from their `metrics.csv` (matplotlib, Agg backend, PNG):
a metric's train rows (smoothed over a window of logged rows) and its validation rows against
the step, one colour per run."""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen before pyplot loads)
import numpy as np  # noqa: E402

SMOOTHING_ROWS = 10


def read_curve(run: Path, metric: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(steps, values) of `metric` per phase ("train", "val") in `run`/metrics.csv; rows where
    the metric is empty are left out. A run without the file or the column is an error."""
    path = Path(run) / "metrics.csv"
    if not path.is_file():
        raise ValueError(f"{run} has no metrics.csv; give the --out folder of a `train` run")
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if rows and metric not in rows[0]:
        raise ValueError(f"{path} has no column {metric!r} (its columns: {', '.join(rows[0])})")
    curves = {}
    for phase in ("train", "val"):
        kept = [r for r in rows if r["phase"] == phase and r[metric] not in ("", None)]
        curves[phase] = (np.array([int(r["step"]) for r in kept]),
                         np.array([float(r[metric]) for r in kept]))
    return curves


def smooth(values: np.ndarray, window: int = SMOOTHING_ROWS) -> np.ndarray:
    """Trailing mean over up to `window` values (the first ones average what there is)."""
    sums = np.cumsum(np.concatenate([[0.0], values]))
    starts = np.maximum(np.arange(len(values)) + 1 - window, 0)
    return (sums[1:] - sums[starts]) / (np.arange(len(values)) + 1 - starts)


def plot_curves(runs: Sequence[Path], out: Path, metrics: Sequence[str] = ("loss",),
                log_scale: bool = True) -> Path:
    """One panel per metric: every run's smoothed train curve (thin) and validation curve
    (dots); writes and returns `out`."""
    curves_of = {metric: [read_curve(run, metric) for run in runs] for metric in metrics}
    figure, axes = plt.subplots(1, len(metrics), figsize=(5.0 * len(metrics), 3.6),
                                squeeze=False)
    for axis, metric in zip(axes[0], metrics, strict=True):
        for index, (run, curves) in enumerate(zip(runs, curves_of[metric], strict=True)):
            colour = f"C{index}"
            steps, values = curves["train"]
            if len(values):
                axis.plot(steps, smooth(values), color=colour, linewidth=0.8, alpha=0.7,
                          label=f"{Path(run).name} train")
            steps, values = curves["val"]
            if len(values):
                axis.plot(steps, values, "o-", color=colour, markersize=3,
                          label=f"{Path(run).name} val")
        axis.set_xlabel("step")
        axis.set_ylabel(metric)
        if log_scale and metric.startswith("loss"):
            axis.set_yscale("log")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    figure.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=120)
    plt.close(figure)
    return out


def curve_main(argv: Sequence[str], prog: str = "train curve") -> int:
    """`train curve RUN [RUN ...] --out PNG`: plot runs' metrics; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Plot the training curves of one or more runs (any trainer's "
        "metrics.csv): train rows smoothed, validation rows as dots, one colour per run.")
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (train --out)")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--metrics", nargs="+", default=["loss"],
                        help="metrics.csv columns, one panel each (default: loss)")
    parser.add_argument("--linear", action="store_true", help="linear y axis for losses")
    args = parser.parse_args(argv)
    try:
        path = plot_curves(args.runs, args.out, args.metrics, log_scale=not args.linear)
    except ValueError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
