"""End-to-end tests of `datagen supervise` with the real tetrahedralizer, libigl and Parquet."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.sparse as sp
import trimesh

import schemas
from datagen.geometry.tetwild import signed_volumes
from datagen.jobs.manifest import committed_shards
from tests.conftest import REPO, run_datagen
from tests.fixtures.meshes import write_bad_meshes, write_good_meshes
from tests.fixtures.pictures import near_colour, pixels, saturated

TAB_BLUE, TAB_RED = (31, 119, 180), (214, 39, 40)

def rows(data: Path) -> list[dict]:
    tables = [schemas.read_shard(p, "supervision") for p in committed_shards(data, "supervision")]
    return pa.concat_tables(tables).to_pylist()


def full_laplacian(row: dict) -> sp.csr_matrix:
    n = row["n_points"]
    upper = sp.coo_matrix((row["L_vals"], (row["L_rows"], row["L_cols"])), shape=(n, n))
    return (upper + sp.triu(upper, k=1).T).tocsr()


def test_ground_truth_checks_hold_on_what_is_read_back(supervision_data: Path) -> None:
    samples = rows(supervision_data)
    assert len(samples) == 5
    assert {r["split"] for r in samples} == {"train", "val", "test"}
    for row in samples:
        n, k = row["n_points"], row["k"]
        points = np.asarray(row["points"], dtype=np.float64)
        L = full_laplacian(row)
        scale = abs(L.diagonal()).max()
        assert abs(L - L.T).max() <= 1e-12 * scale
        assert np.abs(np.asarray(L.sum(axis=1))).max() <= 1e-8 * scale
        assert (L.diagonal() < 0).all()
        mass = np.asarray(row["mass"])
        assert (mass > 0).all()
        np.testing.assert_allclose(row["inv_mass"], 1 / mass, rtol=1e-6)
        tets = np.asarray(row["tets"])
        assert (signed_volumes(points, tets) > 0).all()
        knn = np.asarray(row["knn"]).reshape(n, k)
        assert not (knn == np.arange(n)[:, None]).any()
        labels = np.asarray(row["L_knn"]).reshape(n, k)
        expected = np.asarray(L[np.repeat(np.arange(n), k), knn.ravel()]).reshape(n, k)
        np.testing.assert_allclose(labels, expected, rtol=1e-6, atol=0)
        np.testing.assert_array_equal(np.asarray(row["W_knn"]).reshape(n, k), labels != 0)
        brute = np.sort(np.linalg.norm(points[:200, None] - points[None], axis=2), axis=1)
        found = np.linalg.norm(points[:200, None] - points[knn[:200]], axis=2)
        np.testing.assert_allclose(np.sort(found, axis=1), brute[:, 1 : k + 1], atol=1e-6)
        surface = np.asarray(row["surface_vertices"], dtype=np.float64)
        assert np.isclose(np.linalg.norm(surface, axis=1).max(), 1.0, atol=1e-6)
        assert row["L_scale"] > 0 and row["inv_mass_scale"] > 0
        assert 0.05 < row["negative_L_fraction"] < 0.5


def test_knn_pairs_across_a_gap_are_never_edges(supervision_data: Path) -> None:
    row = next(r for r in rows(supervision_data) if r["mesh_id"] == "two_spheres")
    n, k = row["n_points"], row["k"]
    points = np.asarray(row["points"])
    knn = np.asarray(row["knn"]).reshape(n, k)
    W = np.asarray(row["W_knn"]).reshape(n, k)
    side = points[:, 0] > 0
    crossing = side[:, None] != side[knn]
    assert crossing.sum() > 50, "the close spheres should put neighbours across the gap"
    assert (W[crossing] == 0).all()
    assert W[~crossing].sum() > 0.2 * (~crossing).sum()


def test_bad_inputs_become_failure_rows_and_good_meshes_land(tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "good_sphere.ply")
    trimesh.creation.torus(1.0, 0.4).export(meshes / "good_torus.obj")
    write_bad_meshes(meshes)

    done = run_datagen("supervise", "--meshes", str(meshes), "--out", str(tmp_path / "data"),
                       "--quality", "fast", "--quiet", check=False)
    assert done.returncode == 1, done.stderr
    failures = {r["source"]: r for r in pq.read_table(tmp_path / "data/failures.parquet")
                .to_pylist()}
    assert set(failures) == {"empty.obj", "noise.obj", "nan.obj", "degenerate.obj", "flat.ply",
                             "dangling.obj"}
    for failure in failures.values():
        assert failure["message"] and "\n" not in failure["message"]
    assert "non-finite" in failures["nan.obj"]["message"]
    assert "zero surface area" in failures["degenerate.obj"]["message"]
    assert failures["dangling.obj"]["step"] == "read"
    assert failures["flat.ply"]["step"] == "tetrahedralize"
    landed = {r["source"]: r for r in rows(tmp_path / "data")}
    # Open, non-manifold and multi-piece surfaces still enclose volume: fTetWild fills them by
    # winding number, and the row records whether the input was watertight.
    assert set(landed) == {"good_sphere.ply", "good_torus.obj", "open_bowl.ply",
                           "nonmanifold_edge.ply", "three_pieces.stl"}
    assert landed["open_bowl.ply"]["watertight"] is False
    assert landed["good_torus.obj"]["watertight"] is True
    for message in ("empty.obj", "nan.obj", "dangling.obj"):
        assert any(message in line and "FAILED" in line for line in
                   (done.stdout + done.stderr).splitlines())


def test_missing_directory_is_a_clear_error(tmp_path: Path) -> None:
    done = run_datagen("supervise", "--meshes", str(tmp_path / "absent"), "--out",
                       str(tmp_path / "data"), check=False)
    assert done.returncode == 2
    assert done.stderr.strip().startswith("error:") and "absent" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_sigkill_then_rerun_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    names = write_good_meshes(tmp_path / "meshes")
    data = tmp_path / "data"
    command = [sys.executable, "-m", "datagen.cli", "supervise", "--meshes",
               str(tmp_path / "meshes"), "--out", str(data), "--quality", "fast",
               "--shard-size", "1", "--quiet"]
    job = subprocess.Popen(command, cwd=REPO, start_new_session=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        manifest = data / "manifest.json"
        if manifest.exists() and len(json.loads(manifest.read_text())["units"]) >= 2:
            break
        time.sleep(0.05)
    os.killpg(job.pid, signal.SIGKILL)
    job.wait()
    committed_before = len(json.loads((data / "manifest.json").read_text())["units"])
    assert 2 <= committed_before < len(names), "kill should land mid-run"
    for path in committed_shards(data, "supervision"):
        pq.read_metadata(path)
    run_datagen(*command[3:])
    samples = rows(data)
    assert sorted(r["source"] for r in samples) == names
    assert len({r["sample_id"] for r in samples}) == len(names)
    leftovers = [p.name for p in (data / "supervision").iterdir() if not p.name.startswith("part")]
    assert leftovers == []


def test_rerun_from_cached_tets_is_byte_identical_and_k_makes_new_units(
    supervision_data: Path, tmp_path: Path
) -> None:
    meshes = tmp_path / "meshes"
    write_good_meshes(meshes)
    data = tmp_path / "data"
    # Reuse the session's tet cache: the same normalized surfaces hash to the same entries.
    (data / "cache").mkdir(parents=True)
    (data / "cache" / "tets").symlink_to(supervision_data / "cache" / "tets")
    args = ["supervise", "--meshes", str(meshes), "--out", str(data), "--quality", "fast",
            "--seed", "1", "--shard-size", "2", "--split-fractions", "0.6", "0.2", "0.2",
            "--quiet"]
    run_datagen(*args)
    ours = committed_shards(data, "supervision")
    theirs = committed_shards(supervision_data, "supervision")
    assert [p.read_bytes() for p in ours] == [p.read_bytes() for p in theirs]
    units = len(ours)
    again = run_datagen(*args)
    assert f"0 computed, {units} already committed" in again.stdout
    changed = run_datagen(*args[:-1], "--k", "16", "--quiet")
    assert f"{units} computed, 0 already committed" in changed.stdout
    assert {r["k"] for r in rows(data)} == {16}
    assert len(committed_shards(data, "supervision")) == units


def test_only_splits_writes_a_full_runs_rows_of_those_splits(supervision_data: Path,
                                                              tmp_path: Path) -> None:
    write_good_meshes(tmp_path / "meshes")
    data = tmp_path / "data"
    (data / "cache").mkdir(parents=True)
    (data / "cache" / "tets").symlink_to(supervision_data / "cache" / "tets")
    done = run_datagen("supervise", "--meshes", str(tmp_path / "meshes"), "--out", str(data),
                       "--quality", "fast", "--seed", "1", "--split-fractions", "0.6", "0.2",
                       "0.2", "--only-splits", "val", "test", "--quiet")
    full = [row for row in rows(supervision_data) if row["split"] in ("val", "test")]
    assert "2 of 5 meshes in the val and test splits" in done.stdout
    assert sorted(r["sample_id"] for r in rows(data)) == sorted(r["sample_id"] for r in full)
    assert {r["split"] for r in rows(data)} == {"val", "test"}
    none = run_datagen("supervise", "--meshes", str(tmp_path / "meshes"), "--out",
                       str(tmp_path / "none"), "--split-fractions", "1", "0", "0",
                       "--only-splits", "test", check=False)
    assert none.returncode == 2 and "none of the 5 meshes" in none.stderr


def test_shards_open_without_project_code(supervision_dir: Path) -> None:
    import duckdb
    import pandas as pd

    first = sorted(supervision_dir.glob("part-*.parquet"))[0]
    table = pq.read_table(first)
    assert table.num_rows >= 1
    frame = pd.read_parquet(first)
    assert len(frame["points"].iloc[0]) == frame["n_points"].iloc[0]
    pattern = str(supervision_dir / "part-*.parquet")
    [(count, points)] = duckdb.sql(
        f"select count(*), sum(n_points) from read_parquet('{pattern}')").fetchall()
    assert count == 5 and points > 1000
    meta = schemas.schema_metadata(table.schema)
    assert "label_normalization" in meta


def test_reader_rejects_another_schema_version(supervision_dir: Path, tmp_path: Path) -> None:
    table = pq.read_table(sorted(supervision_dir.glob("part-*.parquet"))[0])
    metadata = {**table.schema.metadata, schemas.VERSION_KEY: b"999"}
    pq.write_table(table.replace_schema_metadata(metadata), tmp_path / "future.parquet")
    with pytest.raises(schemas.SchemaError, match="version 999"):
        schemas.read_shard(tmp_path / "future.parquet", "supervision")


def test_inspect_prints_summary_and_draws_a_picture(supervision_data: Path,
                                                    tmp_path: Path) -> None:
    done = run_datagen("inspect", str(supervision_data), "--picture", str(tmp_path / "s.png"))
    assert "samples: 5" in done.stdout and "edge label W=1" in done.stdout
    image = pixels(tmp_path / "s.png")
    # Left panel (its colour bar excluded): points coloured by mass, ~10k coloured pixels for
    # the box; right: edges blue (L > 0, ~3k pixels) and red (L < 0, ~1k).
    assert saturated(image[:, : int(0.37 * image.shape[1])]) > 2000
    assert near_colour(image, TAB_BLUE) > 500 and near_colour(image, TAB_RED) > 100


def test_process_pool_writes_the_same_shards_as_one_worker(
    supervision_data: Path, tmp_path: Path
) -> None:
    write_good_meshes(tmp_path / "meshes")
    data = tmp_path / "data"
    (data / "cache").mkdir(parents=True)
    (data / "cache" / "tets").symlink_to(supervision_data / "cache" / "tets")
    run_datagen("supervise", "--meshes", str(tmp_path / "meshes"), "--out", str(data),
                "--quality", "fast", "--seed", "1", "--shard-size", "2", "--split-fractions",
                "0.6", "0.2", "0.2", "--workers", "2", "--quiet")
    ours = [p.read_bytes() for p in committed_shards(data, "supervision")]
    assert ours == [p.read_bytes() for p in committed_shards(supervision_data, "supervision")]


def test_characters_metadata_splits_by_subject_and_carries_pose_family(tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    files = []
    for subject in range(4):
        for pose in range(2):
            name = f"subject-{subject}/pose-{pose}.ply"
            (meshes / name).parent.mkdir(parents=True, exist_ok=True)
            sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0 + 0.1 * pose)
            sphere.apply_scale([1.0, 1.0 + 0.2 * subject, 1.0])
            sphere.export(meshes / name)
            files.append({"file": name, "subject": f"subject-{subject}", "pose": f"pose-{pose}",
                          "topology": "icosphere-2", "pose_family": ("free", "legs-crossed")[pose],
                          "gap_arm_l_torso": 0.2, "gap_arm_r_torso": 0.1 + subject,
                          "gap_legs": 0.05 * pose})
    pq.write_table(pa.Table.from_pylist(files), meshes / "metadata.parquet")
    run_datagen("supervise", "--meshes", str(meshes), "--out", str(tmp_path / "data"),
                "--quality", "fast", "--seed", "3", "--split-fractions", "0.5", "0.25", "0.25",
                "--quiet")
    samples = rows(tmp_path / "data")
    assert len(samples) == 8
    by_subject: dict[str, set[str]] = {}
    for row in samples:
        assert row["group"] == row["subject"] and row["topology"] == "icosphere-2"
        pose = int(row["pose"][-1])
        assert row["pose_family"] == ("free", "legs-crossed")[pose]
        assert row["contact_gap"] == pytest.approx(min(0.2, 0.1 + int(row["subject"][-1]),
                                                       0.05 * pose))
        by_subject.setdefault(row["subject"], set()).add(row["split"])
    assert all(len(splits) == 1 for splits in by_subject.values())
    assert len(set().union(*by_subject.values())) >= 2


def test_a_second_job_on_the_same_dataset_is_refused(tmp_path: Path) -> None:
    import fcntl

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "sphere.ply")
    data = tmp_path / "data"
    data.mkdir()
    with open(data / ".lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        done = run_datagen("supervise", "--meshes", str(meshes), "--out", str(data), check=False)
    assert done.returncode == 2 and "another job is writing" in done.stderr
