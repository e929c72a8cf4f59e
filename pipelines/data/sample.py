"""One training sample in memory, and L at any of its pairs from its stored full L."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Sample:
    """One shape with normalized labels: points [n, 3], knn [n, k], L and W at the KNN pairs,
    inverse masses [n], and (for uniform pair sampling) the full upper-triangle L as sorted
    keys i * n + j with values."""

    sample_id: str
    points: np.ndarray
    knn: np.ndarray
    L: np.ndarray
    W: np.ndarray
    inv_mass: np.ndarray
    full_keys: np.ndarray | None = None
    full_values: np.ndarray | None = None


def full_L_values(sample: Sample, rows: np.ndarray, partners: np.ndarray) -> np.ndarray:
    """L at pairs (rows[r], partners[r, s]) from the sample's full L (upper-triangle keys
    i * n + j, sorted, with values); zero where the pair is no tet edge."""
    n = len(sample.points)
    low = np.minimum(rows[:, None], partners)
    keys = low * n + np.maximum(rows[:, None], partners)
    where = np.clip(np.searchsorted(sample.full_keys, keys), 0, len(sample.full_keys) - 1)
    found = sample.full_keys[where] == keys
    return np.where(found, sample.full_values[where], 0.0).astype(np.float32)
