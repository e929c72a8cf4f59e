"""Tests of the `characters` stage with the real anny body model (small runs, shared cache)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
import trimesh
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

import schemas

REPO = Path(__file__).resolve().parents[2]
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / ".cache/anny"))
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".cache/warp"))

# The cache folders must be set before anny is imported.
from datagen.characters.contacts import REST_GAP, TOUCH_DISTANCE  # noqa: E402
from datagen.characters.model import PHENOTYPE_RANGES, load_model, part_labels  # noqa: E402
from datagen.characters.writer import write_characters  # noqa: E402

SUBJECTS, POSES, SEED = 2, 2, 0


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 subjects x 2 poses run; tests that change files work on a copy."""
    out = tmp_path_factory.mktemp("characters") / "meshes"
    write_characters(out, SUBJECTS, POSES, SEED, progress=False)
    return out


def metadata(out: Path) -> list[dict]:
    return schemas.read_shard(out / "metadata.parquet", "characters").to_pylist()


def vertices(path: Path) -> np.ndarray:
    return np.asarray(trimesh.load(path, process=False).vertices)


def reference_gaps(rest: np.ndarray, posed: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """The gap columns by brute force over all vertex pairs, as the Contacts section defines
    them: over the first part's vertices at least REST_GAP from the second part at rest, the
    smallest posed distance to the second part."""

    def gap(first: str, second: str) -> float:
        a, b = labels == first, labels == second
        far = cdist(rest[a], rest[b]).min(axis=1) >= REST_GAP
        return float(cdist(posed[a][far], posed[b]).min())

    return {
        "gap_arm_l_torso": gap("arm.L", "torso"),
        "gap_arm_r_torso": gap("arm.R", "torso"),
        "gap_legs": min(gap("leg.L", "leg.R"), gap("leg.R", "leg.L")),
    }


def files(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}


def test_one_mesh_and_one_row_per_subject_and_pose(run: Path) -> None:
    rows = metadata(run)
    meshes = sorted(p.relative_to(run).as_posix() for p in run.rglob("*.ply"))
    assert meshes == sorted(row["file"] for row in rows)
    assert [(row["subject"], row["pose"]) for row in rows] == [
        (f"subject-{s:04d}", f"pose-{p:02d}") for s in range(SUBJECTS) for p in range(POSES)
    ]
    assert {row["seed"] for row in rows} == {SEED}
    assert {row["topology"] for row in rows} == {"anny-noeyes-notongue"}
    assert [row["pose_family"] for row in rows[:POSES]] == ["rest", "arms-against-body"]
    assert not [p for p in run.rglob("*") if p.name.endswith(".partial")]
    conventions = schemas.schema_metadata(pq.read_schema(run / "metadata.parquet"))
    assert "vertex i corresponds" in conventions["correspondence"]
    assert conventions["units"].startswith("metres")


def test_meshes_share_faces_and_are_single_watertight_pieces(run: Path) -> None:
    rows = metadata(run)
    meshes = [trimesh.load(run / row["file"], process=False) for row in rows]
    model = load_model()
    for mesh, row in zip(meshes, rows, strict=True):
        np.testing.assert_array_equal(mesh.faces, model.faces.numpy())
        assert len(mesh.vertices) == row["n_vertices"] == len(model.template_vertices)
        assert len(mesh.faces) == row["n_faces"]
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
        assert row["watertight"]


def test_metadata_reproduces_each_mesh_through_anny_forward(run: Path) -> None:
    model = load_model()
    for row in metadata(run):
        pose = torch.eye(4, dtype=model.dtype).repeat(1, len(model.bone_labels), 1, 1)
        for bone, rotvec in json.loads(row["pose_parameters"]).items():
            matrix = Rotation.from_rotvec(rotvec).as_matrix()
            pose[0, model.bone_labels.index(bone), :3, :3] = torch.from_numpy(matrix)
        phenotype = {k: torch.tensor([v]) for k, v in json.loads(row["phenotype"]).items()}
        with torch.no_grad():
            expected = model(pose_parameters=pose, phenotype_kwargs=phenotype)["vertices"][0]
        np.testing.assert_allclose(vertices(run / row["file"]), expected.numpy(), atol=1e-6)


def test_every_phenotype_label_is_drawn_within_its_range(run: Path) -> None:
    labels = load_model().phenotype_labels
    by_subject = {row["subject"]: json.loads(row["phenotype"]) for row in metadata(run)}
    for phenotype in by_subject.values():
        assert list(phenotype) == labels
        for label, value in phenotype.items():
            low, high = PHENOTYPE_RANGES[label]
            assert low <= value <= high
    first, second = by_subject.values()
    assert all(first[label] != second[label] for label in labels)


def test_poses_of_a_subject_differ(run: Path) -> None:
    rest = vertices(run / "subject-0000/pose-00.ply")
    posed = vertices(run / "subject-0000/pose-01.ply")
    assert np.linalg.norm(posed - rest, axis=1).max() > 0.1
    first, second = (json.loads(row["pose_angles"]) for row in metadata(run)[:2])
    assert first != second


def test_same_seed_is_byte_identical_and_another_seed_changes_shapes(
    run: Path, tmp_path: Path
) -> None:
    write_characters(tmp_path / "again", SUBJECTS, POSES, SEED, progress=False)
    assert files(tmp_path / "again") == files(run)
    write_characters(tmp_path / "other", SUBJECTS, POSES, SEED + 1, progress=False)
    for subject in ("subject-0000", "subject-0001"):
        ours = vertices(run / subject / "pose-00.ply")
        theirs = vertices(tmp_path / "other" / subject / "pose-00.ply")
        assert np.abs(ours - theirs).max() > 0.01


def test_a_larger_run_keeps_the_smaller_runs_meshes(run: Path, tmp_path: Path) -> None:
    write_characters(tmp_path / "larger", SUBJECTS + 1, POSES + 1, SEED, progress=False)
    larger = files(tmp_path / "larger")
    assert all(larger[name] == data for name, data in files(run).items() if name.endswith(".ply"))


def test_rerun_skips_complete_meshes_and_refuses_foreign_ones(run: Path, tmp_path: Path) -> None:
    out = tmp_path / "meshes"
    shutil.copytree(run, out)
    original = files(out)
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*.ply")}
    killed = out / "subject-0001/pose-01.ply"
    killed.unlink()
    partial = original[killed.relative_to(out).as_posix()][:100]
    killed.with_name(".pose-01.ply.partial").write_bytes(partial)
    write_characters(out, SUBJECTS, POSES, SEED, progress=False)
    stale = killed.with_name(".pose-01.ply.partial").relative_to(out).as_posix()
    assert files(out) == {**original, stale: partial}  # the killed run's partial is never read
    assert all(p.stat().st_mtime_ns == stamp for p, stamp in stamps.items() if p != killed)
    foreign = out / "subject-0000/pose-01.ply"
    foreign.write_bytes(original["subject-0001/pose-01.ply"])
    with pytest.raises(ValueError, match="differs from what this run makes"):
        write_characters(out, SUBJECTS, POSES, SEED, progress=False)


def test_contact_families_touch_and_legs_cross(tmp_path: Path) -> None:
    """Over 20 poses the hard cases occur: arms against the torso, one leg across the other."""
    write_characters(tmp_path, 2, 10, seed=3, progress=False)
    rows = metadata(tmp_path)
    labels = part_labels()
    families = {row["pose_family"] for row in rows}
    assert families == {"rest", "free", "arms-against-body", "legs-crossed"}
    for row in rows:
        rest = vertices(tmp_path / row["subject"] / "pose-00.ply")
        posed = vertices(tmp_path / row["file"])
        gaps = reference_gaps(rest, posed, labels)
        for column, gap in gaps.items():
            assert gap == pytest.approx(row[column], abs=1e-5)
        angles = json.loads(row["pose_angles"])
        if row["pose_family"] == "rest":
            assert min(gaps.values()) >= REST_GAP
        if row["pose_family"] == "arms-against-body":
            assert min(gaps["gap_arm_l_torso"], gaps["gap_arm_r_torso"]) < TOUCH_DISTANCE
        if row["pose_family"] == "legs-crossed":
            assert gaps["gap_legs"] < TOUCH_DISTANCE
            cross, sign = ("L", 1.0) if angles["hip.L.abduction"] < 0 else ("R", -1.0)
            leg = labels == f"leg.{cross}"
            foot = leg & (rest[:, 2] < rest[leg, 2].min() + 0.1)
            assert sign * posed[foot, 0].mean() < 0, "the crossing foot passes the midline"


def test_bad_arguments_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least 1"):
        write_characters(tmp_path, 0, 2, SEED, progress=False)
    with pytest.raises(ValueError, match="non-negative"):
        write_characters(tmp_path, 1, 1, -1, progress=False)
    with pytest.raises(ValueError, match="unsupported topology"):
        write_characters(tmp_path, 1, 1, SEED, topology="smplx", progress=False)
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        write_characters(tmp_path / "file", 1, 1, SEED, progress=False)
