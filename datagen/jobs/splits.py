"""Train/val/test assignment by group key, stable under added inputs and worker order."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from datagen.jobs.runner import InputItem

SPLITS = ("train", "val", "test")


def assign_split(group: str, seed: int, fractions: tuple[float, float, float]) -> str:
    """Deterministic train/val/test from the group key and seed alone, so one group never
    lands in two splits and adding inputs never moves existing groups."""
    digest = hashlib.sha256(f"{seed}\0{group}".encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2**64
    edges = np.cumsum(fractions) / sum(fractions)
    return SPLITS[int(np.searchsorted(edges, u, side="right"))]


def group_key(item: InputItem, split_by: str) -> str:
    """The split group: the subject for characters, else the file stem (or the full source)."""
    if split_by == "auto":
        split_by = "subject" if item.extra.get("subject") else "stem"
    if split_by == "subject":
        if not item.extra.get("subject"):
            raise ValueError(f"--split-by subject but {item.source} has no subject metadata")
        return str(item.extra["subject"])
    if split_by == "stem":
        return Path(item.source).stem
    return item.source
