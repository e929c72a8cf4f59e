"""Tables of a benchmark run: the paper's Table 1 layout in Markdown and CSV, per-shape rows and
the failures, all written under one report folder."""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pipelines.evaluation.methods import ATTRIBUTION, MAIN, ORACLE_SURFACE
from pipelines.evaluation.protocol import METRICS, REFERENCE, EvalResult

METRIC_TITLES = {
    "weight_l1": "Weight L1 (x100)",
    "chamfer": "Chamfer",
    "hausdorff": "Hausdorff",
}
PER_SHAPE_FIELDS = ["sample_id", "mesh_id", "method", "shape_family", "pose_family", "contact",
                    "handles", "deformations", *METRICS, "seconds", "operator_seconds",
                    "weights_seconds"]
GROUP_TITLES = {
    MAIN: "Main comparison: every method reads only the evaluated points",
    ORACLE_SURFACE: "Oracle surface: reconstructions from the exact input surface (not a fair "
                    "comparison; an upper bound of the reconstruction baselines)",
    ATTRIBUTION: "Error attribution: where the learned method's error comes from",
}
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
        row = {key: first.get(key) for key in ("sample_id", "mesh_id", "method", "shape_family",
                                                "pose_family", "contact", "handles")}
        row["deformations"] = len(records)
        for key in (*METRICS, "seconds", "operator_seconds", "weights_seconds"):
            row[key] = float(np.mean([r[key] for r in records]))
        rows.append(row)
    return rows


def table_rows(result: EvalResult, methods: list[str] | None = None,
               where: Callable[[dict], bool] | None = None) -> list[dict]:
    """One row per method (all, or `methods`): for each handle count, the mean of each metric
    over shapes (those `where` keeps), the shapes scored, the failures and the mean time."""
    shapes = [r for r in per_shape_rows(result) if where is None or where(r)]
    failures = {(f["method"], f["handles"], f["sample_id"]) for f in result.failures}
    rows = []
    for method in methods if methods is not None else result.methods:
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


def group_methods(result: EvalResult, group: str) -> list[str]:
    """The methods of one report group, in the order they were run."""
    return [m for m in result.methods if result.groups.get(m, MAIN) == group]


def _number(value: float) -> str:
    return "n/a" if np.isnan(value) else f"{value:.4g}"


def markdown_table(result: EvalResult, methods: list[str] | None = None) -> str:
    """Table 1 in Markdown: methods as rows; each metric, then failures and time, per count."""
    counts = result.config.handle_counts
    header = ["Method"]
    for key in METRICS:
        header += [f"{METRIC_TITLES[key]} h={c}" for c in counts]
    header += [f"Failures h={c}" for c in counts] + [f"Time (s) h={c}" for c in counts]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in table_rows(result, methods):
        cells = [row["method"]]
        for key in METRICS:
            cells += [_number(row[f"{key}_{c}"]) for c in counts]
        cells += [str(row[f"failures_{c}"]) for c in counts]
        cells += [_number(row[f"seconds_{c}"]) for c in counts]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def breakdown_rows(result: EvalResult, methods: list[str]) -> list[dict]:
    """Weight L1 per method, handle count and subset of shapes: each shape family (rows split
    by family), each pose family, and shapes whose limbs touch against those where they are
    apart (where the metadata says)."""
    rows = []
    shapes = per_shape_rows(result)
    subsets = [("shape_family", v) for v in sorted({r["shape_family"] for r in shapes} - {None})]
    subsets += [("pose_family", v) for v in sorted({r["pose_family"] for r in shapes} - {None})]
    subsets += [("contact", v) for v in sorted({r["contact"] for r in shapes} - {None})]
    for key, value in subsets:
        for row in table_rows(result, methods, lambda r, k=key, v=value: r[k] == v):
            rows.append({"subset": f"{key}={value}", "method": row["method"],
                         **{f"weight_l1_{c}": row[f"weight_l1_{c}"]
                            for c in result.config.handle_counts},
                         **{f"shapes_{c}": row[f"shapes_{c}"]
                            for c in result.config.handle_counts}})
    return rows


def _breakdown_markdown(result: EvalResult, rows: list[dict]) -> str:
    counts = result.config.handle_counts
    header = ["Shapes", "Method", *(f"Weight L1 (x100) h={c}" for c in counts),
              *(f"Shapes h={c}" for c in counts)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join([row["subset"], row["method"],
                                        *(_number(row[f"weight_l1_{c}"]) for c in counts),
                                        *(str(row[f"shapes_{c}"]) for c in counts)]) + " |")
    return "\n".join(lines)


def _given(result: EvalResult) -> str:
    lines = ["## What each method was given", ""]
    lines += [f"- **{m}**: {result.given.get(m, 'the evaluated points')}" for m in result.methods]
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
    """Write report.md, table.csv (the main comparison), per_shape.csv, failures.csv, and
    where there are such rows oracle_surface.csv, attribution.csv and breakdown.csv, under
    `out`; returns them by name."""
    out.mkdir(parents=True, exist_ok=True)
    names = ["report.md", "table.csv", "per_shape.csv", "failures.csv"]
    report = ["# Deformation benchmark", ""]
    tables = {}
    for group, csv_name in ((MAIN, "table.csv"), (ORACLE_SURFACE, "oracle_surface.csv"),
                            (ATTRIBUTION, "attribution.csv")):
        methods = group_methods(result, group)
        if methods or group == MAIN:
            report += [f"## {GROUP_TITLES[group]}", "", markdown_table(result, methods), ""]
            tables[csv_name] = table_rows(result, methods)
            names += [] if csv_name in names else [csv_name]
    breakdown = breakdown_rows(result, group_methods(result, MAIN))
    if breakdown:
        report += ["## Weight L1 by shape family, pose family and contact (main comparison)", "",
                   _breakdown_markdown(result, breakdown), ""]
        names.append("breakdown.csv")
    paths = {name: out / name for name in names}
    report += [_given(result), "", _settings(result), "", DEFINITIONS]
    paths["report.md"].write_text("\n".join(report))
    for csv_name, rows in tables.items():
        _write_csv(paths[csv_name], rows, list(rows[0]) if rows else ["method"])
    if breakdown:
        _write_csv(paths["breakdown.csv"], breakdown, list(breakdown[0]))
    _write_csv(paths["per_shape.csv"], per_shape_rows(result), PER_SHAPE_FIELDS)
    _write_csv(paths["failures.csv"], result.failures, FAILURE_FIELDS)
    return paths


def write_ablation(result: EvalResult, out: Path) -> Path:
    """ablation.csv (one row per variant, the main table's columns) and ablation.md under
    `out`; returns the CSV."""
    out.mkdir(parents=True, exist_ok=True)
    rows = table_rows(result)
    _write_csv(out / "ablation.csv", rows, list(rows[0]) if rows else ["method"])
    (out / "ablation.md").write_text("\n".join(["# Ablation (the paper's Table 4)", "",
                                                 markdown_table(result), "",
                                                 _settings(result), "", DEFINITIONS]))
    return out / "ablation.csv"
