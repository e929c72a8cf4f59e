"""The Delaunay carving classifier: its features, labels, trainer and benchmark method, on
real fTetWild meshes and the fixture's supervision shards."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import igl
import numpy as np
import pytest
import torch
import trimesh

from pipelines.carving.classifier import (
    CarvingNet,
    inside_probability,
    load_carving,
    load_carving_checkpoint,
)
from pipelines.carving.config import CARVING_PRESETS
from pipelines.carving.examples import build_examples, load_examples, row_examples
from pipelines.carving.features import _OWN, N_FEATURES, tet_features
from pipelines.carving.labels import inside_labels
from pipelines.carving.laplacian import carved_laplacian
from pipelines.carving.loop import train_carving
from pipelines.cli import main as popout
from pipelines.evaluation.baselines.delaunay import delaunay_tets
from pipelines.shipped_models import DEFAULT_CARVING
from pipelines.trainer.run_options import RunOptions
from pipelines.training.cli import main as train_cli
from tests.fixtures.tetmesh import capsule_tets

QUIET = RunOptions(progress=False, log_every=1)
TINY_MODEL, TINY_FIT = CARVING_PRESETS["tiny"]
SHORT = dataclasses.replace(TINY_FIT, epochs=2, batch_size=2048)


@pytest.fixture(scope="module")
def two_capsules(tmp_path_factory: pytest.TempPathFactory) -> tuple[np.ndarray, np.ndarray]:
    """Two capsule tet meshes side by side with a gap, as one mesh (points, tets)."""
    V, T = capsule_tets(tmp_path_factory.mktemp("capsule"))
    shifted = V + np.array([1.0, 0.0, 0.0])
    return np.concatenate([V, shifted]), np.concatenate([T, T + len(V)])


def test_features_are_finite_and_do_not_depend_on_the_scale(two_capsules) -> None:
    points = two_capsules[0]
    delaunay = delaunay_tets(points)
    features = tet_features(points, delaunay)
    assert features.shape == (len(delaunay.tets), N_FEATURES)
    assert np.isfinite(features).all()
    # Qhull breaks the capsule's cospherical ties differently at another scale, so the tets
    # both triangulations share are compared, on their own features (the first _OWN); the
    # ball-pivoting surface moves a little too, so its winding number (column 5) is compared
    # by the side of 1/2 it falls on.
    other = delaunay_tets(points * 7.0)
    scaled = tet_features(points * 7.0, other)
    keys = {tuple(sorted(t)): i for i, t in enumerate(other.tets.tolist())}
    pairs = [(i, keys[tuple(sorted(t))]) for i, t in enumerate(delaunay.tets.tolist())
             if tuple(sorted(t)) in keys]
    assert len(pairs) > 0.8 * len(delaunay.tets)
    mine, theirs = (np.array(side) for side in zip(*pairs, strict=True))
    close = np.isclose(scaled[theirs, :_OWN], features[mine, :_OWN], rtol=1e-3, atol=1e-3)
    assert np.delete(close, 5, axis=1).mean(axis=0).min() > 0.95
    assert np.mean((scaled[theirs, 5] > 0.5) == (features[mine, 5] > 0.5)) > 0.95


def test_labels_keep_each_capsule_and_drop_the_gap(two_capsules) -> None:
    points, tets = two_capsules
    delaunay = delaunay_tets(points)
    inside = inside_labels(points, delaunay.tets, tets)
    right = points[:, 0] > 0.5
    joins = right[delaunay.tets].any(axis=1) & ~right[delaunay.tets].all(axis=1)
    assert joins.any() and not inside[joins].any()
    kept = abs(igl.volume(points, delaunay.tets[inside])).sum()
    assert kept == pytest.approx(abs(igl.volume(points, tets)).sum(), rel=0.02)


def test_examples_are_built_once_and_resume(supervision_dir: Path, tmp_path: Path) -> None:
    files = build_examples([supervision_dir], "train", tmp_path, progress=False)
    assert files and all(f.is_file() for f in files)
    stamps = [f.stat().st_mtime_ns for f in files]
    files[0].unlink()
    again = build_examples([supervision_dir], "train", tmp_path, progress=False)
    assert again == files and [f.stat().st_mtime_ns for f in files[1:]] == stamps[1:]
    assert not list(tmp_path.glob("*.partial.npz"))
    with np.load(files[0]) as data:
        assert data["X"].shape[1] == N_FEATURES and 0 < data["y"].mean() < 1


def test_resumed_run_ends_with_the_same_weights_as_an_uninterrupted_one(
        supervision_dir: Path, tmp_path: Path) -> None:
    whole, pieces = tmp_path / "whole", tmp_path / "pieces"
    done = train_carving([supervision_dir], whole, TINY_MODEL, SHORT, QUIET)
    first = train_carving([supervision_dir], pieces, TINY_MODEL, SHORT,
                          dataclasses.replace(QUIET, max_steps=1))
    assert first.stopped_early and first.progress.global_step == 1
    train_carving([supervision_dir], pieces, TINY_MODEL, SHORT,
                  dataclasses.replace(QUIET, resume=True))
    a, b = load_carving_checkpoint(whole / "last.pt"), load_carving_checkpoint(pieces / "last.pt")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert a["progress"] == b["progress"] and not done.stopped_early


def test_trained_classifier_beats_the_majority_class(supervision_dir: Path,
                                                      tmp_path: Path) -> None:
    # The fixture's val shape is convex (every tet inside), so the fit is judged on the train
    # tets: the majority class, a constant answer, is the floor to beat.
    train_carving([supervision_dir], tmp_path / "run", TINY_MODEL,
                  dataclasses.replace(TINY_FIT, epochs=8), QUIET)
    model = load_carving(tmp_path / "run" / "best.pt")
    files = build_examples([supervision_dir], "train", tmp_path / "run" / "examples" / "train",
                           progress=False)
    X, y = load_examples(files)
    accuracy = ((inside_probability(model, X) > 0.5) == y).mean()
    assert accuracy > max(y.mean(), 1 - y.mean()) + 0.05


def test_carved_laplacian_follows_igl_convention(two_capsules) -> None:
    points = two_capsules[0]
    torch.manual_seed(0)
    model = CarvingNet(TINY_MODEL)
    L, mass = carved_laplacian(points, model)
    assert L.shape == (len(points),) * 2 and mass.shape == (len(points),)
    assert abs(L - L.T).max() < 1e-9 * abs(L).max()
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-9 * abs(L).max())
    assert np.all(mass > 0)


def test_row_examples_label_as_many_tets_as_the_delaunay_has(two_capsules) -> None:
    points, tets = two_capsules
    X, y = row_examples(points, tets)
    assert len(X) == len(y) == len(delaunay_tets(points).tets)


def test_train_carving_command_and_evaluate_with_its_checkpoint(
        supervision_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    assert train_cli(["carving", "--shards", str(supervision_dir), "--out", str(run),
                      "--config", "tiny", "--no-progress"]) == 0
    assert "val loss" in capsys.readouterr().out
    assert train_cli(["carving", "--shards", str(supervision_dir), "--out", str(run),
                      "--config", "tiny", "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert train_cli(["carving", "--shards", str(tmp_path / "none"), "--out",
                      str(tmp_path / "other"), "--no-progress"]) == 2
    assert "no shard folder" in capsys.readouterr().err
    out = tmp_path / "report"
    assert popout(["evaluate", "--shards", str(supervision_dir), "--carving",
                   str(run / "best.pt"), "--methods", "learned_carving", "--handles", "6",
                   "--deformations", "1", "--figures", "0", "--out", str(out),
                   "--quiet"]) == 0
    with (out / "table.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r["method"] for r in rows] == ["learned_carving"]
    assert np.isfinite(float(rows[0]["weight_l1_6"]))
    assert popout(["evaluate", "--shards", str(supervision_dir), "--methods",
                   "learned_carving", "--out", str(out), "--quiet"]) != 0


def test_popout_deform_with_the_shipped_carving_classifier(two_capsules, tmp_path: Path) -> None:
    points = two_capsules[0] * 3.0 - 1.0
    handles = [0, 300, len(points) // 2, len(points) - 1]
    moved = points[handles] + np.array([[0.3, 0, 0], [0, 0.2, 0], [0, 0, 0], [0.1, 0.1, 0]])
    trimesh.PointCloud(points).export(tmp_path / "in.ply")
    (tmp_path / "handles.txt").write_text("".join(f"{i}\n" for i in handles))
    (tmp_path / "targets.txt").write_text("".join(" ".join(map(str, t)) + "\n" for t in moved))
    out, weights_out = tmp_path / "out.ply", tmp_path / "w.npy"
    assert popout(["deform", "--points", str(tmp_path / "in.ply"), "--handles",
                   str(tmp_path / "handles.txt"), "--targets", str(tmp_path / "targets.txt"),
                   "--carving", str(DEFAULT_CARVING), "--out", str(out), "--weights-out",
                   str(weights_out)]) == 0
    weights = np.load(weights_out)
    assert weights.shape == (len(points), len(handles))
    assert np.allclose(weights.sum(axis=1), 1.0)
    assert np.allclose(np.asarray(trimesh.load(out).vertices)[handles], moved, atol=1e-5)
    # the same translation on every handle moves every point by it
    (tmp_path / "targets.txt").write_text(
        "".join(" ".join(map(str, t)) + "\n" for t in points[handles] + [0.5, -0.25, 1.0]))
    assert popout(["deform", "--points", str(tmp_path / "in.ply"), "--handles",
                   str(tmp_path / "handles.txt"), "--targets", str(tmp_path / "targets.txt"),
                   "--carving", str(DEFAULT_CARVING), "--out", str(out)]) == 0
    assert np.allclose(np.asarray(trimesh.load(out).vertices), points + [0.5, -0.25, 1.0],
                       atol=1e-5)
