"""Creatures for the zero-shot test set: watertight single solids, reproducible from the seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import trimesh
from datagen.creatures.assemble import CreatureRanges, creature

from tests.conftest import run_datagen


def test_creatures_are_single_watertight_solids_fixed_by_the_seed(tmp_path: Path) -> None:
    run_datagen("creatures", "--out", str(tmp_path / "a"), "--count", "4", "--seed", "3",
                "--quiet")
    run_datagen("creatures", "--out", str(tmp_path / "b"), "--count", "4", "--seed", "3",
                "--quiet")
    names = sorted(p.name for p in (tmp_path / "a").glob("*.ply"))
    assert names == [f"creature-{i:04d}.ply" for i in range(4)]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
        mesh = trimesh.load(tmp_path / "a" / name)
        assert mesh.is_watertight and mesh.body_count == 1 and mesh.volume > 0
    rows = pq.read_table(tmp_path / "a" / "metadata.parquet").to_pylist()
    assert [r["file"] for r in rows] == names
    assert {r["pose_family"] for r in rows} <= {"limbs-close", "free"}


def test_close_limbs_leave_a_thin_gap() -> None:
    # Twin limbs run side by side: stepping outward from some surface points re-enters the
    # solid within the drawn gap. Measured on 3 seeds: 3-7 of 500 probes with the pair, none
    # without it.
    ranges = CreatureRanges(limbs=(2, 2), close_pair=1.0, close_gap=(0.04, 0.04))
    mesh, close = creature(np.random.default_rng(0), ranges)
    assert close and mesh.is_watertight
    surface = mesh.sample(20000, seed=0)
    inward = -mesh.face_normals[mesh.nearest.on_surface(surface)[2]]
    outside_then_in = []
    for point, direction in zip(surface[::40], inward[::40], strict=True):
        probe = point - direction * np.linspace(0.005, 0.06, 12)[:, None]  # outward steps
        inside = mesh.contains(probe)
        outside_then_in.append(bool((~inside[:3]).all() and inside[3:].any()))
    assert any(outside_then_in)


def test_a_count_below_one_is_a_one_line_error(tmp_path: Path) -> None:
    done = run_datagen("creatures", "--out", str(tmp_path / "c"), "--count", "0", check=False)
    assert done.returncode == 2
    assert done.stderr.strip() == "error: --count must be at least 1, got 0"
    assert not (tmp_path / "c").exists()
