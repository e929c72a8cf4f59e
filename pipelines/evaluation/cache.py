"""An on-disk cache of a method's weights per shape and handle count.

A baseline's weights depend only on the evaluated points, the handles and the solver settings,
and the reconstruction baselines spend most of the benchmark's time (surface reconstruction and
fTetWild per shape). With a cache, rerunning the benchmark for a new checkpoint or an ablation
recomputes only the learned rows. fTetWild is not bit-reproducible from run to run, so reusing
the cached weights also keeps the baseline rows of successive reports identical. A method's
failure on a shape (fTetWild timing out on an APSS surface costs 300 s) is kept as well, so a
rerun reports it again instead of spending that time once more; `--retry-failures` tries again.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from schemas.io import atomic_write_bytes

# Bump when a cached method's computation changes, so that old entries are never reused.
CACHE_VERSION = 2


@dataclass(frozen=True)
class CachedWeights:
    """A method's weights on one shape for one handle set, and the seconds they took."""

    weights: np.ndarray
    operator_seconds: float
    weights_seconds: float


@dataclass(frozen=True)
class WeightCache:
    """Weights stored as `ROOT/<method>/<key>.npz`, keyed by everything they depend on, and
    failures as `<key>.failure.json` (ignored, so the method runs again, when
    `retry_failures`)."""

    root: Path
    retry_failures: bool = False

    def key(self, method: str, settings: tuple, points: np.ndarray,
            handles: np.ndarray) -> str:
        """A digest of the method's name and settings, the points and the handle indices."""
        digest = hashlib.sha256(repr((CACHE_VERSION, method, settings)).encode())
        digest.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(handles, dtype=np.int64).tobytes())
        return digest.hexdigest()[:32]

    def _path(self, method: str, key: str) -> Path:
        return self.root / method.replace("/", "_") / f"{key}.npz"

    def load(self, method: str, key: str) -> CachedWeights | None:
        """The stored entry, or None when there is none (or it cannot be read)."""
        path = self._path(method, key)
        if not path.is_file():
            return None
        try:
            with np.load(path) as stored:
                return CachedWeights(stored["weights"], float(stored["operator_seconds"]),
                                     float(stored["weights_seconds"]))
        except (OSError, ValueError, KeyError):  # a damaged entry is recomputed, not trusted
            return None

    def _failure_path(self, method: str, key: str) -> Path:
        return self.root / method.replace("/", "_") / f"{key}.failure.json"

    def load_failure(self, method: str, key: str) -> dict | None:
        """The stored failure record, or None when there is none, it cannot be read or the
        cache retries failures."""
        if self.retry_failures:
            return None
        path = self._failure_path(method, key)
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):  # missing or damaged: the method runs again
            return None
        return record if isinstance(record, dict) else None

    def store_failure(self, method: str, key: str, record: dict) -> None:
        """Commit a failure record (`protocol._failure`'s fields) atomically."""
        path = self._failure_path(method, key)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, json.dumps(record, sort_keys=True).encode())

    def store(self, method: str, key: str, entry: CachedWeights) -> None:
        """Commit an entry atomically (a reader never sees a partial file)."""
        buffer = io.BytesIO()
        np.savez(buffer, weights=entry.weights, operator_seconds=entry.operator_seconds,
                 weights_seconds=entry.weights_seconds)
        path = self._path(method, key)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, buffer.getvalue())
