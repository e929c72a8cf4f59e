"""Tables of a benchmark run: the paper's Table 1 layout in Markdown and CSV, per-shape rows and
the failures, all written under one report folder."""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from pipelines.evaluation.protocol import METRICS, REFERENCE, EvalResult

METRIC_TITLES = {
    "weight_l1": "Weight L1 (x100)",
    "chamfer": "Chamfer",
    "hausdorff": "Hausdorff",
}
PER_SHAPE_FIELDS = ["sample_id", "mesh_id", "method", "handles", "deformations", *METRICS,
                    "seconds", "operator_seconds", "weights_seconds"]
FAILURE_FIELDS = ["sample_id", "mesh_id", "method", "handles", "stage", "error", "message",
                  "seconds"]

DEFINITIONS = """\
## Metrics

All distances are in the normalized frame of the shape (its input surface fits the unit sphere
about its bounding-box centre), on the n points of the shape (the tet-mesh vertices). W is the
n x h matrix of reference weights (bounded biharmonic weights from the ground-truth
A = L M^-1 L + eps I of the tet mesh), W' the method's weights on the same points and handles.
P is the reference deformation of the points (the handle translations blended by W), P' the
deformation with W' and the same handle targets.

- **Weight L1 (x100)**: 100 * mean over points i and handles j of |W_ij - W'_ij|.
- **Chamfer**: the average of (mean over p in P of the distance to the nearest point of P')
  and (mean over p' in P' of the distance to the nearest point of P): symmetric, unsquared
  Euclidean distances.
- **Hausdorff**: max of (max over p in P of the distance to the nearest point of P') and
  (max over p' in P' of the distance to the nearest point of P).
- Each table value is the mean over shapes of the per-shape value, a shape's value being the
  mean over its deformations (Weight L1 does not depend on the deformation). A method's mean
  covers only the shapes it did not fail on; **Failures** counts the others.
- **Time (s)**: mean wall time per shape to get the method's weights for one handle count:
  the method's per-shape work (operator, reconstruction, network) plus the weight solve.
"""


def per_shape_rows(result: EvalResult) -> list[dict]:
    """One row per (shape, method, handle count): metrics averaged over the deformations."""
    groups: dict[tuple[str, str, int], list[dict]] = defaultdict(list)
    for record in result.records:
        groups[record["sample_id"], record["method"], record["handles"]].append(record)
    rows = []
    for records in groups.values():
        first = records[0]
        row = {key: first[key] for key in ("sample_id", "mesh_id", "method", "handles")}
        row["deformations"] = len(records)
        for key in (*METRICS, "seconds", "operator_seconds", "weights_seconds"):
            row[key] = float(np.mean([r[key] for r in records]))
        rows.append(row)
    return rows


def table_rows(result: EvalResult) -> list[dict]:
    """One row per method: for each handle count, the mean of each metric over shapes, the
    shapes scored, the failures and the mean time."""
    shapes = per_shape_rows(result)
    failures = {(f["method"], f["handles"], f["sample_id"]) for f in result.failures}
    rows = []
    for method in result.methods:
        row: dict = {"method": method}
        for count in result.config.handle_counts:
            mine = [r for r in shapes if r["method"] == method and r["handles"] == count]
            for key in (*METRICS, "seconds"):
                row[f"{key}_{count}"] = float(np.mean([r[key] for r in mine])) if mine \
                    else float("nan")
            row[f"shapes_{count}"] = len(mine)
            row[f"failures_{count}"] = sum(1 for m, c, _ in failures if m == method
                                           and c == count)
        rows.append(row)
    return rows


def _number(value: float) -> str:
    return "n/a" if np.isnan(value) else f"{value:.4g}"


def markdown_table(result: EvalResult) -> str:
    """Table 1 in Markdown: methods as rows; each metric, then failures and time, per count."""
    counts = result.config.handle_counts
    header = ["Method"]
    for key in METRICS:
        header += [f"{METRIC_TITLES[key]} h={c}" for c in counts]
    header += [f"Failures h={c}" for c in counts] + [f"Time (s) h={c}" for c in counts]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in table_rows(result):
        cells = [row["method"]]
        for key in METRICS:
            cells += [_number(row[f"{key}_{c}"]) for c in counts]
        cells += [str(row[f"failures_{c}"]) for c in counts]
        cells += [_number(row[f"seconds_{c}"]) for c in counts]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _settings(result: EvalResult) -> str:
    config = result.config
    deformations = defaultdict(set)
    for record in result.records:
        deformations[record["sample_id"]].add(record["target"])
    kinds = sorted({t.split(":")[0].split("-")[0] for ts in deformations.values() for t in ts})
    unscored = {f["sample_id"] for f in result.failures if f["method"] == REFERENCE}
    return "\n".join([
        "## Settings",
        "",
        f"- split: {config.split}; shapes: {len(result.shapes)}; handle counts: "
        f"{', '.join(map(str, config.handle_counts))}; seed: {config.seed}",
        f"- deformations per shape: up to {config.deformations} (targets from: "
        f"{', '.join(kinds) or 'none'}; 'pose' = another pose of the subject through surface "
        f"correspondence, 'random' = random smooth handle displacements, the largest "
        f"{config.displacement} of the handles' bounding-box diagonal)",
        f"- failures in all: {len(result.failures)} (listed in failures.csv); shapes not "
        f"scored because their reference weights failed: {len(unscored)}",
    ])


def _write_csv(path: Path, rows: list[dict], fields: list[str]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def write_tables(result: EvalResult, out: Path) -> dict[str, Path]:
    """Write report.md, table.csv, per_shape.csv and failures.csv under `out`; returns them
    by name."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in
             ("report.md", "table.csv", "per_shape.csv", "failures.csv")}
    report = ["# Deformation benchmark", "", markdown_table(result), "", _settings(result), "",
              DEFINITIONS]
    paths["report.md"].write_text("\n".join(report))
    rows = table_rows(result)
    _write_csv(paths["table.csv"], rows, list(rows[0]) if rows else ["method"])
    _write_csv(paths["per_shape.csv"], per_shape_rows(result), PER_SHAPE_FIELDS)
    _write_csv(paths["failures.csv"], result.failures, FAILURE_FIELDS)
    return paths
