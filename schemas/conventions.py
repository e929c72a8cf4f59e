"""Conventions that writers and readers of shards share, written once and read as data.

- the normalized frame: a shape's bounding-box centre at the origin, its farthest point at 1;
- label scales: which per-row column each label is divided by (the schema metadata says so);
- how L is stored: the upper triangle (diagonal included) in COO form;
- split names, the deterministic split of a group, the held-out shape families; when body
  parts touch;
- generators seeded by the job seed and a content key, never by order or worker.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import scipy.sparse as sp

from schemas.io import SchemaError

SPLITS = ("train", "val", "test")
# Shape families (`datagen creatures`) held out of training as a whole: every instance is test.
# Each shares its ingredients with a seen family (cartoons: bipeds; multipeds: quadrupeds;
# tentacled: serpents) or is the earlier zero-shot set (capsules); robots (hard edges) and
# winged (flat parts) stay seen, so no kind of part is never trained on.
UNSEEN_FAMILIES = ("capsules", "cartoons", "multipeds", "tentacled")
# Body parts closer than this (metres, the characters' units) touch: `datagen characters`
# records the gaps, the benchmark breaks its scores down by them.
TOUCH_DISTANCE = 0.01
SCALED_LABELS = ("L_knn", "inv_mass")


def unit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and scale of the normalized frame: normalized = (points - centre) / scale.

    The centre is the bounding-box centre and the scale the largest distance from it, so the
    normalized points fit the unit sphere. The scale is 0 when all points coincide.
    """
    points = np.asarray(points, dtype=np.float64)
    center = (points.min(axis=0) + points.max(axis=0)) / 2.0
    return center, float(np.linalg.norm(points - center, axis=1).max())


def to_unit_sphere(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Points in the normalized frame, with the centre and scale that undo it.

    Raises ValueError when the points have no extent.
    """
    center, scale = unit_sphere(points)
    if not scale > 0:
        raise ValueError("all points coincide: the shape has no extent")
    return (np.asarray(points, dtype=np.float64) - center) / scale, center, scale


def label_scales(metadata: dict[str, Any], columns: list[str]) -> dict[str, str]:
    """Label column -> the per-row column it is divided by, from a shard's schema metadata.

    `metadata["label_normalization"][label]["divide_by"]` names the column; it must be one of
    `columns` (the shard's column names).
    """
    rules = metadata.get("label_normalization", {})
    scales = {}
    for label in SCALED_LABELS:
        column = rules.get(label, {}).get("divide_by") if isinstance(rules.get(label), dict) \
            else None
        if column not in columns:
            raise SchemaError(f"the shard metadata does not say which column normalizes {label}")
        scales[label] = column
    return scales


def upper_triangle(L: sp.spmatrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COO rows, columns and values of L's upper triangle, diagonal included, row-major."""
    upper = sp.triu(L, format="csr")
    upper.sort_indices()
    coo = upper.tocoo()
    return coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data.astype(np.float64)


def full_laplacian(n: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray
                   ) -> sp.csr_array:
    """The full symmetric [n, n] L from its stored upper triangle (`upper_triangle`)."""
    if len(rows) != len(cols) or len(rows) != len(vals):
        raise SchemaError("L_rows, L_cols and L_vals differ in length")
    if len(rows) and (np.any(rows > cols) or max(rows.max(), cols.max()) >= n):
        raise SchemaError("L COO entries are not an upper triangle over the points")
    off = rows != cols
    all_rows = np.concatenate([rows, cols[off]])
    all_cols = np.concatenate([cols, rows[off]])
    all_vals = np.concatenate([vals, vals[off]])
    return sp.csr_array((all_vals, (all_rows, all_cols)), shape=(n, n))


def check_split(split: str) -> str:
    """`split` itself, or ValueError naming the valid splits."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return split


def assign_split(group: str, seed: int, fractions: tuple[float, float, float]) -> str:
    """Deterministic train/val/test from the group key and seed alone, so one group never
    lands in two splits and adding inputs never moves existing groups."""
    digest = hashlib.sha256(f"{seed}\0{group}".encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2**64
    edges = np.cumsum(fractions) / sum(fractions)
    return SPLITS[int(np.searchsorted(edges, u, side="right"))]


def assign_family_split(family: str, subject: str, seed: int,
                        fractions: tuple[float, float, float]) -> str:
    """The split of an instance of a shape family: test for every instance of an
    UNSEEN_FAMILIES family (the held-out families), else `assign_split` of the subject, so a
    seen family's test instances are its held-out instances."""
    if family in UNSEEN_FAMILIES:
        return "test"
    return assign_split(subject, seed, fractions)


def shape_family(group: str, subject: str | None) -> str | None:
    """The shape family of a supervision row from its split key: a row split by family has the
    key family/subject (`datagen.jobs.splits.group_key`); None for a row split otherwise."""
    family, _, rest = group.partition("/")
    return family if subject is not None and rest == subject else None


def keyed_rng(seed: int, *keys: str) -> np.random.Generator:
    """A generator that depends only on (seed, keys): an input's content hash, a sample id, a
    salt naming the draw. Never on input order or worker, so reruns and engines agree."""
    digest = hashlib.sha256("\0".join((str(seed), *keys)).encode()).digest()
    return np.random.Generator(np.random.PCG64(np.frombuffer(digest, dtype=np.uint32)))
