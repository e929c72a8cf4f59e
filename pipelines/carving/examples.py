"""Training examples for the carving classifier: each shard row's Delaunay tets, their
features and inside labels, cached one file per row so an interrupted build resumes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
from tqdm import tqdm

from pipelines.carving.features import tet_features
from pipelines.carving.labels import inside_labels
from pipelines.evaluation.baselines import BaselineFailure
from pipelines.evaluation.baselines.delaunay import delaunay_tets

_COLUMNS = ["sample_id", "points", "tets"]


def build_examples(shards: list[Path], split: str, cache: Path, *,
                   progress: bool = True) -> list[Path]:
    """Write `cache/<sample_id>.npz` (features X [m, f], labels y [m]) for every row of
    `split` in the shard folders that has none yet; return every row's file, once per sample
    id (a row that two folders hold counts once). A row whose points have no Delaunay
    tetrahedralization is skipped with a message."""
    cache.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for folder in shards:
        dataset = ds.dataset(folder, format="parquet")
        rows = dataset.to_table(columns=["sample_id"], filter=ds.field("split") == split)
        ids = [i for i in dict.fromkeys(rows.column("sample_id").to_pylist())
               if cache / f"{i}.npz" not in files]
        todo = [i for i in ids if not (cache / f"{i}.npz").exists()]
        files += [cache / f"{i}.npz" for i in ids]
        if not todo:
            continue
        table = dataset.to_table(columns=_COLUMNS, filter=ds.field("sample_id").isin(todo))
        for row in tqdm(table.to_pylist(), desc=f"carving examples {folder.name}/{split}",
                        disable=not progress):
            try:
                X, y = row_examples(np.asarray(row["points"]), np.asarray(row["tets"]))
            except BaselineFailure as error:
                tqdm.write(f"skipped {row['sample_id']}: {error}")
                files.remove(cache / f"{row['sample_id']}.npz")
                continue
            partial = cache / f"{row['sample_id']}.partial.npz"
            np.savez(partial, X=X, y=y)
            os.replace(partial, cache / f"{row['sample_id']}.npz")
    return files


def row_examples(points: np.ndarray, mesh_tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Features [m, f] and inside labels [m] of the Delaunay tets of one row's points."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    delaunay = delaunay_tets(points)
    mesh_tets = np.asarray(mesh_tets, dtype=np.int64).reshape(-1, 4)
    return tet_features(points, delaunay), inside_labels(points, delaunay.tets, mesh_tets)


def load_examples(files: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """All rows' features and labels, stacked."""
    X, y = [], []
    for file in files:
        with np.load(file) as data:
            X.append(data["X"])
            y.append(data["y"])
    return np.concatenate(X), np.concatenate(y)
