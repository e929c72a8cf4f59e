"""`datagen inspect --picture`: one supervision sample drawn for a person to check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

import schemas
from datagen.jobs.manifest import committed_shards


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
