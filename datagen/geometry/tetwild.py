"""Volume meshing: fTetWild in a child process, a content-hash cache, orientation repair.

fTetWild is native code that can crash or hang, writes files into its working directory and is
not deterministic, so it runs in a child process with a timeout inside a scratch directory, and
its output is cached by the hash of (normalized surface, parameters): the cached tet mesh *is*
the stage's output, and everything computed from it is deterministic.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from datagen.geometry.errors import InputError
from schemas import atomic_path


@dataclass(frozen=True)
class TetParams:
    """The fTetWild knobs that change the output (see fTetWild's documentation)."""

    edge_length_fac: float = 0.05
    epsilon: float = 2e-3
    stop_energy: float = 10.0
    num_opt_iter: int = 80

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


# Measured on a 13k-vertex anny body (2 cores): fast ~2.3k tet vertices in ~8 s,
# default ~3k in ~15 s, fine ~6.5k (fTetWild's own defaults) in ~32 s.
PRESETS: dict[str, TetParams] = {
    "fast": TetParams(epsilon=2e-3, stop_energy=20.0, num_opt_iter=20),
    "default": TetParams(epsilon=2e-3),
    "fine": TetParams(epsilon=1e-3),
}


@dataclass(frozen=True)
class TetMesh:
    """A tet mesh with positively oriented tets and the wall time that made it."""

    vertices: np.ndarray
    tets: np.ndarray
    seconds: float


def tet_cache_key(vertices: np.ndarray, faces: np.ndarray, params: TetParams) -> str:
    """Content hash of the normalized surface and the parameters."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    digest.update(params.to_json().encode())
    return digest.hexdigest()


def tetrahedralize(
    vertices: np.ndarray,
    faces: np.ndarray,
    params: TetParams,
    cache_dir: Path,
    timeout: float = 600.0,
    threads: int = 0,
) -> TetMesh:
    """The tet mesh of a closed-ish surface, from the cache when present."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    cached = cache_dir / f"{tet_cache_key(vertices, faces, params)}.npz"
    if cached.exists():
        return _read_tets(cached)
    with tempfile.TemporaryDirectory(prefix="tetwild-", dir=cache_dir) as scratch:
        scratch_dir = Path(scratch)
        np.savez(scratch_dir / "surface.npz", vertices=vertices, faces=faces)
        result = scratch_dir / "tets.npz"
        start = time.perf_counter()
        _run_worker(scratch_dir, params, threads, timeout)
        seconds = time.perf_counter() - start
        with np.load(result) as data:
            tet_vertices, tets = data["vertices"], data["tets"]
        tet_vertices, tets = _clean(tet_vertices, tets)
        with atomic_path(cached) as partial, open(partial, "wb") as handle:
            np.savez(handle, vertices=tet_vertices, tets=tets, seconds=np.float64(seconds))
    return TetMesh(tet_vertices, tets, seconds)


def _run_worker(scratch: Path, params: TetParams, threads: int, timeout: float) -> None:
    command = [sys.executable, "-m", "datagen.geometry.tetwild_worker", params.to_json(),
               str(threads)]
    try:
        done = subprocess.run(
            command, cwd=scratch, timeout=timeout, capture_output=True, text=True, check=False
        )
    except subprocess.TimeoutExpired as exc:
        raise InputError("tetrahedralize", f"fTetWild timed out after {timeout:.0f} s") from exc
    if done.returncode < 0:
        raise InputError("tetrahedralize", f"fTetWild crashed (signal {-done.returncode}); "
                         "the surface may enclose no volume")
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise InputError("tetrahedralize", f"fTetWild failed (exit {done.returncode}): {tail}")
    if not (scratch / "tets.npz").exists():
        raise InputError("tetrahedralize", "fTetWild wrote no tet mesh")


def _read_tets(path: Path) -> TetMesh:
    with np.load(path) as data:
        return TetMesh(data["vertices"], data["tets"], float(data["seconds"]))


def signed_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume of each tet; positive for the orientation libigl expects."""
    a, b, c, d = (vertices[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def _clean(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices and flip negatively oriented tets."""
    if len(tets) == 0:
        raise InputError("tetrahedralize", "fTetWild produced no tetrahedra (no enclosed volume)")
    used, inverse = np.unique(tets.ravel(), return_inverse=True)
    vertices = np.ascontiguousarray(vertices[used], dtype=np.float64)
    tets = inverse.reshape(-1, 4).astype(np.int32)
    flip = signed_volumes(vertices, tets) < 0
    tets[flip] = tets[flip][:, [1, 0, 2, 3]]
    return vertices, np.ascontiguousarray(tets)
