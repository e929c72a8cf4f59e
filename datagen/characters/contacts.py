"""Contacts between body parts: which vertex sets are compared, their gaps, touching.

Contacts
    Parts are those of `datagen.characters.model.part_labels`. A gap between two parts is the
    smallest vertex distance between them over the vertices of the first part that lie at least
    4 cm (REST_GAP) from the second part in the subject's rest pose (so the armpit and the crotch,
    which touch at rest, do not count); the legs' gap is the smaller of left-to-right and
    right-to-left. Gaps under 1 cm (TOUCH_DISTANCE) count as touching. Each row of the metadata
    records the gaps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from schemas.conventions import TOUCH_DISTANCE

REST_GAP = 0.04

CONTACT_PAIRS: dict[str, tuple[tuple[str, str], ...]] = {
    "gap_arm_l_torso": (("arm.L", "torso"),),
    "gap_arm_r_torso": (("arm.R", "torso"),),
    "gap_legs": (("leg.L", "leg.R"), ("leg.R", "leg.L")),
}

Pair = tuple[np.ndarray, np.ndarray]


def _contact_pair(rest: np.ndarray, labels: np.ndarray, first: str, second: str) -> Pair:
    """Indices of the `first` vertices at least REST_GAP from `second` at rest, and of `second`."""
    a = np.flatnonzero(labels == first)
    b = np.flatnonzero(labels == second)
    distance = cKDTree(rest[b]).query(rest[a])[0]
    return a[distance >= REST_GAP], b


def rest_pairs(rest: np.ndarray, labels: np.ndarray) -> dict[tuple[str, str], Pair]:
    """The `_contact_pair` of every part pair of CONTACT_PAIRS, from one subject's rest mesh."""
    return {
        pair: _contact_pair(rest, labels, *pair)
        for column_pairs in CONTACT_PAIRS.values()
        for pair in column_pairs
    }


def _gap(vertices: np.ndarray, pair: Pair) -> float:
    """Smallest distance between the two index sets of `pair` on `vertices`."""
    a, b = pair
    return float(cKDTree(vertices[b]).query(vertices[a])[0].min())


def touches(vertices: np.ndarray, pair: Pair) -> bool:
    """Whether the pair's gap is under TOUCH_DISTANCE (a bounded query: far points stop early)."""
    a, b = pair
    distance = cKDTree(vertices[b]).query(vertices[a], distance_upper_bound=TOUCH_DISTANCE)[0]
    return bool(np.isfinite(distance).any())


def gaps(pairs: dict[tuple[str, str], Pair], vertices: np.ndarray) -> dict[str, float]:
    """The CONTACT_PAIRS gaps (metres) of one posed mesh, from its subject's `rest_pairs`."""
    return {
        column: min(_gap(vertices, pairs[pair]) for pair in column_pairs)
        for column, column_pairs in CONTACT_PAIRS.items()
    }
