"""Benchmark: pipelines.deform.bbw against libigl's igl.bbw on the same ground-truth tet mesh.

Both solve the same per-handle QPs (A = L M^-1 L, cotangent L, barycentric M) in the same run,
so the ratio is meaningful on a shared, noisy machine. Prints the times (ours in one process and
with the default worker processes, one per CPU, whose time includes starting the forkserver
they come from) and ratios, the largest difference of the
row-normalized weights, libigl's own largest bound violation (a check that its active set
converged), and our interior-point steps per handle. With
--tight-reference it also compares both against Clarabel run to a 1e-12 gap (slow), since
igl.bbw is not exact on sliver-rich meshes.

    .venv/bin/python tests/benchmarks/bench_bbw.py --shape body --handles 16
    .venv/bin/python tests/benchmarks/bench_bbw.py --shape capsule
    .venv/bin/python tests/benchmarks/bench_bbw.py --mesh-cache /tmp/bbw-meshes

fTetWild's meshes differ from run to run, and igl.bbw's time with them (8.8 to 21 s on the
body): --mesh-cache keeps the first run's meshes so later runs compare code on the same ones.
BBW.md beside this file records the measurements behind the solver's design.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import clarabel
import igl
import numpy as np
import pytetwild
import scipy.sparse as sp
import trimesh

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / ".cache/anny"))
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".cache/warp"))

from datagen.geometry.cpus import usable_cpus  # noqa: E402
from pipelines.deform.bbw import solve_bbw  # noqa: E402
from pipelines.deform.handles import farthest_point_handles  # noqa: E402

# fTetWild settings giving about 4k tet vertices on each shape.
TETWILD = {
    "body": {"epsilon": 1e-3, "stop_energy": 20, "num_opt_iter": 20},
    "capsule": {"edge_length_fac": 0.033},
}


def body_surface() -> tuple[np.ndarray, np.ndarray]:
    """The anny body model in its rest pose (one watertight piece)."""
    import anny
    import torch

    model = anny.Anny(topology="anny-noeyes-notongue")
    rest = torch.eye(4).expand(1, len(model.bone_labels), 4, 4)
    vertices = model(pose_parameters=rest)["vertices"][0].detach().numpy()
    return vertices.astype(np.float64), np.asarray(model.faces, dtype=np.int64)


def capsule_surface() -> tuple[np.ndarray, np.ndarray]:
    """A compact solid: a capsule."""
    mesh = trimesh.creation.capsule(height=1.0, radius=0.4, count=[16, 16])
    return mesh.vertices, mesh.faces


def tet_mesh(shape: str, cache: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """The shape's tet mesh: from the cache directory if it holds one, else made by fTetWild
    (and saved there)."""
    cached = cache / f"{shape}.npz" if cache else None
    if cached and cached.exists():
        try:
            with np.load(cached) as saved:
                return saved["V"], saved["T"]
        except (OSError, ValueError, KeyError) as err:
            raise SystemExit(f"{cached} is not a tet mesh saved by this benchmark ({err}); "
                             "delete it to make a new one") from err
    V, T = tetwild(shape)
    if cached:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(cached, V=V, T=T)
    return V, T


def tetwild(shape: str) -> tuple[np.ndarray, np.ndarray]:
    """fTetWild tet mesh of the shape, run in a scratch directory (it writes files there)."""
    V, F = body_surface() if shape == "body" else capsule_surface()
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)
        try:
            tet_V, tet_T = pytetwild.tetrahedralize(V, F.astype(np.int32), **TETWILD[shape])
        finally:
            os.chdir(here)
    return np.asarray(tet_V, dtype=np.float64), np.asarray(tet_T, dtype=np.int64)


def normalized(weights: np.ndarray) -> np.ndarray:
    """Rows divided by their sums (libigl's partition of unity by normalization)."""
    return weights / weights.sum(axis=1, keepdims=True)


def tight_reference(A: sp.csr_matrix, handles: np.ndarray) -> np.ndarray:
    """Raw BBW weights from Clarabel at a 1e-12 gap: an independent, near-exact reference."""
    n, count = A.shape[0], len(handles)
    free = np.setdiff1d(np.arange(n), handles)
    A_ff = A[free][:, free]
    scale = A_ff.diagonal().mean()
    coupling = A[free][:, handles].toarray() / scale
    size = len(free)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
    solver = clarabel.DefaultSolver(
        sp.triu(A_ff / scale, format="csc"), coupling[:, 0],
        sp.vstack([sp.eye(size), -sp.eye(size)], format="csc"),
        np.concatenate([np.ones(size), np.zeros(size)]), [clarabel.NonnegativeConeT(2 * size)],
        settings)
    weights = np.zeros((n, count))
    for col in range(count):
        solver.update(q=coupling[:, col])
        weights[free, col] = np.clip(solver.solve().x, 0.0, 1.0)
    weights[handles, np.arange(count)] = 1.0
    return weights


def run(shape: str, handle_count: int, seed: int, tight: bool, cache: Path | None) -> None:
    """Time both solvers on one shape and print the figures."""
    start = time.perf_counter()
    V, T = tet_mesh(shape, cache)
    print(f"[{shape}] tet mesh: {len(V)} vertices, {len(T)} tets "
          f"({time.perf_counter() - start:.1f} s)")
    handles = farthest_point_handles(V, handle_count, seed)
    L = igl.cotmatrix(V, T)
    M = igl.massmatrix(V, T, igl.MASSMATRIX_TYPE_BARYCENTRIC)

    start = time.perf_counter()
    A = (L @ sp.diags(1.0 / M.diagonal()) @ L).tocsr()
    serial = solve_bbw(A, handles, workers=1)
    serial_seconds = time.perf_counter() - start

    start = time.perf_counter()
    A = (L @ sp.diags(1.0 / M.diagonal()) @ L).tocsr()
    ours = solve_bbw(A, handles)
    ours_seconds = time.perf_counter() - start
    if not np.array_equal(ours.weights, serial.weights):
        print("  WARNING: parallel and serial weights differ")

    start = time.perf_counter()
    reference = igl.bbw(V, T, handles, np.eye(handle_count))
    igl_seconds = time.perf_counter() - start

    difference = np.abs(normalized(ours.weights) - normalized(reference)).max()
    igl_violation = max(0.0, -reference.min(), reference.max() - 1.0)
    print(f"[{shape}] {handle_count} handles")
    print(f"  igl.bbw        {igl_seconds:8.2f} s   (one process)")
    print(f"  pipelines.deform.bbw  {serial_seconds:8.2f} s   one process; ratio "
          f"{igl_seconds / serial_seconds:.2f} x   (A = L M^-1 L built inside the timing)")
    print(f"  pipelines.deform.bbw  {ours_seconds:8.2f} s   {usable_cpus()} processes "
          f"(the default); ratio {igl_seconds / ours_seconds:.2f} x")
    print(f"  max |dw| after normalization: {difference:.2e}")
    print(f"  igl.bbw largest bound violation: {igl_violation:.2e}")
    print(f"  interior-point steps per handle: {ours.iterations.tolist()} "
          f"(total {int(ours.iterations.sum())})")
    if tight:
        exact = normalized(tight_reference(A, handles))
        ours_off = np.abs(normalized(ours.weights) - exact).max()
        igl_off = np.abs(normalized(reference) - exact).max()
        print(f"  max |dw| vs Clarabel at 1e-12: ours {ours_off:.2e}, igl.bbw {igl_off:.2e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", choices=("body", "capsule", "both"), default="both",
                        help="tet mesh to solve on: the anny body, a capsule, or both")
    parser.add_argument("--handles", type=int, default=16, help="number of FPS handles")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first FPS handle")
    parser.add_argument("--tight-reference", action="store_true",
                        help="also compare with Clarabel at a 1e-12 gap (adds about a minute)")
    parser.add_argument("--mesh-cache", type=Path, metavar="DIR",
                        help="load the tet meshes from DIR if there, else save them there")
    args = parser.parse_args()
    for shape in ("body", "capsule") if args.shape == "both" else (args.shape,):
        run(shape, args.handles, args.seed, args.tight_reference, args.mesh_cache)


if __name__ == "__main__":
    main()
