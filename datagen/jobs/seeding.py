"""Per-input random generators derived from the job seed and the input's content."""

from __future__ import annotations

import hashlib

import numpy as np


def item_rng(seed: int, sha256: str, *salt: str) -> np.random.Generator:
    """A generator that depends only on (seed, input content, salt), never on input order or
    worker, so reruns and other engines draw the same values."""
    digest = hashlib.sha256("\0".join((str(seed), sha256, *salt)).encode()).digest()
    return np.random.Generator(np.random.PCG64(np.frombuffer(digest, dtype=np.uint32)))
