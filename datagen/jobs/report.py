"""Human-readable summaries of a dataset folder (`datagen inspect` and every stage's end)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

import schemas
from datagen.jobs.manifest import committed_names
from datagen.jobs.runner import read_failures
from schemas.conventions import SPLITS
from schemas.storage import Storage

STAT_COLUMNS = ("split", "n_points", "n_tets", "L_knn", "W_knn", "inv_mass", "negative_L_fraction")


def _size(nbytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if nbytes < 1024 or unit == "GB":
            return f"{nbytes:.1f} {unit}"
        nbytes /= 1024
    return f"{nbytes:.1f} GB"


def dataset_summary(out: str | Path, kind: str, details: bool = False) -> str:
    """A one-screen text summary of a folder or URI: shards, rows per split, label statistics,
    failures."""
    return "\n".join([*shard_lines(out, kind), *failure_lines(out, details)])


def shard_lines(out: str | Path, kind: str) -> list[str]:
    """The committed shards of one kind (and, for supervision, its statistics)."""
    store = Storage(out)
    names = committed_names(store, kind)
    if not names:
        raise FileNotFoundError(f"{out} holds no committed {kind} shards (run datagen first)")
    lines = [f"{kind} shards: {out}/{kind} ({len(names)} files, "
             f"{_size(sum(store.size(kind, name) for name in names))})"]
    if kind == "supervision":
        lines += _supervision_lines([
            schemas.read_shard(store.path(kind, name), kind, list(STAT_COLUMNS), store.fs)
            for name in names])
    return lines


def failure_lines(out: str | Path, details: bool = False) -> list[str]:
    """The failures table's count and its first rows (all of them with `details`)."""
    failures = read_failures(Storage(out))
    lines = [f"failures: {failures.num_rows}"]
    shown = failures.to_pylist() if details else failures.to_pylist()[:5]
    lines += [f"  {f['source']} [{f['step']}] {f['error_class']}: {f['message']}" for f in shown]
    if failures.num_rows > len(shown):
        lines.append(f"  ... {failures.num_rows - len(shown)} more in {out}/failures.parquet")
    return lines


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
