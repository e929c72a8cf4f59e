"""Human-readable summaries and a picture of a supervision dataset (`datagen inspect`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import schemas
from datagen.jobs.manifest import committed_shards
from datagen.jobs.runner import read_failures
from schemas.conventions import SPLITS

STAT_COLUMNS = ("split", "n_points", "n_tets", "L_knn", "W_knn", "inv_mass", "negative_L_fraction")


def _size(nbytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if nbytes < 1024 or unit == "GB":
            return f"{nbytes:.1f} {unit}"
        nbytes /= 1024
    return f"{nbytes:.1f} GB"


def dataset_summary(out: Path, kind: str, details: bool = False) -> str:
    """A one-screen text summary: shards, rows per split, label statistics, failures."""
    shards = committed_shards(out, kind)
    if not shards:
        raise FileNotFoundError(f"{out} holds no committed {kind} shards (run datagen first)")
    lines = [f"{kind} shards: {out / kind} ({len(shards)} files, "
             f"{_size(sum(p.stat().st_size for p in shards))})"]
    if kind == "supervision":
        lines += _supervision_lines([schemas.read_shard(p, kind, list(STAT_COLUMNS))
                                     for p in shards])
    failures = read_failures(out)
    lines.append(f"failures: {failures.num_rows}")
    shown = failures.to_pylist() if details else failures.to_pylist()[:5]
    lines += [f"  {f['source']} [{f['step']}] {f['error_class']}: {f['message']}" for f in shown]
    if failures.num_rows > len(shown):
        lines.append(f"  ... {failures.num_rows - len(shown)} more in {out / 'failures.parquet'}")
    return "\n".join(lines)


def _supervision_lines(tables: list[pa.Table]) -> list[str]:
    table = pa.concat_tables(tables)
    lines = [f"samples: {table.num_rows}"]
    for split in SPLITS:
        part = table.filter(pc.equal(table["split"], split))
        points = pc.sum(part["n_points"]).as_py() or 0
        lines.append(f"  {split:5s}: {part.num_rows:5d} shapes, {points:8d} points")
    L = pc.list_flatten(table["L_knn"]).to_numpy()
    W = pc.list_flatten(table["W_knn"]).to_numpy()
    inv_mass = pc.list_flatten(table["inv_mass"]).to_numpy()
    n = table["n_points"].to_numpy()
    edges = L[W == 1]
    lines += [
        f"points per shape: min {n.min()}, mean {n.mean():.0f}, max {n.max()}; "
        f"tets per shape: mean {table['n_tets'].to_numpy().mean():.0f}",
        f"KNN pairs: {len(W)}, edge label W=1: {W.mean():.1%}; among edges L_ij < 0: "
        f"{(edges < 0).mean():.1%}",
        f"L_ij on edges: min {edges.min():.3g}, median {np.median(edges):.3g}, "
        f"max {edges.max():.3g}",
        f"M^-1: min {inv_mass.min():.3g}, median {np.median(inv_mass):.3g}, "
        f"max {inv_mass.max():.3g} (max/min {inv_mass.max() / inv_mass.min():.3g})",
    ]
    return lines


def draw_sample(out: Path, picture: Path, index: int = 0, max_edges: int = 4000) -> None:
    """PNG of one sample: points coloured by mass; KNN pairs in a slab coloured by L label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    row = _nth_row(out, index)
    points = np.asarray(row["points"], dtype=np.float64)
    k = row["k"]
    knn = np.asarray(row["knn"]).reshape(-1, k)
    L = np.asarray(row["L_knn"]).reshape(-1, k)
    mass = np.asarray(row["mass"])
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 6))
    shown = left.scatter(points[:, 0], points[:, 2], c=np.log10(mass), s=3, cmap="viridis")
    fig.colorbar(shown, ax=left, label="log10 mass")
    left.set_title(f"{row['mesh_id']}: {len(points)} points (x-z), coloured by mass")
    slab = np.abs(points[:, 1] - np.median(points[:, 1])) < 0.05
    i, j = np.nonzero(slab[:, None] & slab[knn])
    pick = np.linspace(0, len(i) - 1, min(max_edges, len(i))).astype(int) if len(i) else i
    i, j = i[pick], j[pick]
    segments = np.stack([points[i][:, [0, 2]], points[knn[i, j]][:, [0, 2]]], axis=1)
    values = L[i, j]
    colours = np.where(values > 0, "tab:blue", np.where(values < 0, "tab:red", "lightgrey"))
    order = np.argsort(values != 0)
    right.add_collection(LineCollection(segments[order], colors=colours[order], linewidths=0.6))
    right.scatter(points[slab, 0], points[slab, 2], s=2, c="black")
    right.set_title("KNN pairs in a slab: blue L>0, red L<0, grey L=0 (not an edge)")
    for axes in (left, right):
        axes.set_aspect("equal")
        axes.autoscale()
    picture.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(picture, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _nth_row(out: Path, index: int) -> dict:
    seen = 0
    for shard in committed_shards(out, "supervision"):
        rows = pq.ParquetFile(shard).metadata.num_rows
        if index < seen + rows:
            table = schemas.read_shard(shard, "supervision")
            return table.slice(index - seen, 1).to_pylist()[0]
        seen += rows
    raise ValueError(f"sample {index} does not exist: the dataset has {seen} samples")
