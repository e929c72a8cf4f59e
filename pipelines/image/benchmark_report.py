"""What `popout image-benchmark` writes: Table 3 (CSV and Markdown), the per-view rows, the
image check and the Figure 1 panels of the first views."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.image.benchmark import (
    IMAGE_COLUMNS,
    PER_VIEW_COLUMNS,
    BenchmarkSettings,
    ViewFigure,
    summary_rows,
)
from pipelines.image.figures import view_figure

TABLE_COLUMNS = ("method", "weight_l1", "views", "failures")
# The paper's Table 3 (Weight L1 x100 on its held-out renders), for the Markdown table.
PAPER = {"learned": 2.14, "marching_cubes": 3.09}


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, columns)
        writer.writeheader()
        writer.writerows(rows)


def _mean(rows: list[dict[str, Any]], method: str, column: str) -> float:
    values = [r[column] for r in rows if r["method"] == method and not r["error"]]
    return float(np.mean(values)) if values else float("nan")


def markdown(table: list[dict[str, Any]], image_rows: list[dict[str, Any]],
             settings: BenchmarkSettings, split: str) -> str:
    """Table 3 and the image check's means, with the settings that made them."""
    lines = [f"# Table 3 on held-out renders ({split} split, orthographic views)", "",
             f"{settings.handles} farthest-point handles (seed {settings.seed}) on the "
             "reconstructed points; ground truth: the mesh's fTetWild tets "
             f"({settings.truth_quality} preset) with libigl's cotangent L and masses, carried "
             "to the points barycentrically.", "",
             "| method | Weight L1 (x100) | paper | views | failures |", "|---|---|---|---|---|"]
    lines += [f"| {r['method']} | {r['weight_l1']:.2f} | {PAPER.get(r['method'], float('nan')):.2f}"
              f" | {r['views']} | {r['failures']} |" for r in table]
    lines += ["", "## Image check (the truth: the mesh deformed by its ground-truth weights)", "",
              "| method | mask IoU | PSNR (dB) | SSIM |", "|---|---|---|---|"]
    lines += [f"| {r['method']} | {_mean(image_rows, r['method'], 'mask_iou'):.3f} | "
              f"{_mean(image_rows, r['method'], 'psnr'):.2f} | "
              f"{_mean(image_rows, r['method'], 'ssim'):.3f} |" for r in table]
    return "\n".join(lines) + "\n"


def write_report(out: Path, weight_rows: list[dict[str, Any]], image_rows: list[dict[str, Any]],
                 figures: list[ViewFigure], methods: list[str], settings: BenchmarkSettings,
                 split: str) -> str:
    """Write table3.csv, table3_per_view.csv, image_check.csv, table3.md and
    figures/view-K.png into `out`; returns the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    table = summary_rows(weight_rows, methods)
    _write_csv(out / "table3.csv", table, TABLE_COLUMNS)
    _write_csv(out / "table3_per_view.csv", weight_rows, PER_VIEW_COLUMNS)
    _write_csv(out / "image_check.csv", image_rows, IMAGE_COLUMNS)
    text = markdown(table, image_rows, settings, split)
    (out / "table3.md").write_text(text)
    for k, figure in enumerate(figures):
        view_figure(figure, out / "figures" / f"view-{k}.png")
    return text
