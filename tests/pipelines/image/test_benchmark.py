"""`popout image-benchmark`: the ground truth scored against itself on a perfect
reconstruction, and the command end to end on a tiny render set (one mesh, two 64 x 64
orthographic test views, a fresh reconstructor and Laplacian network, fast tet presets)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from datagen.geometry import PRESETS
from pipelines.cli import main as popout
from pipelines.evaluation.baselines import BaselineFailure
from pipelines.evaluation.methods import SolverSettings
from pipelines.image.benchmark import BenchmarkSettings, TruthScene, score_view, summary_rows
from pipelines.image.ground_truth import ground_truth_weights
from pipelines.image.weights import marching_cubes_solver
from pipelines.reconstruction.reconstruct import Reconstruction
from tests.conftest import run_datagen
from tests.fixtures.meshes import capsule_union
from tests.pipelines.image.conftest import Scene

SETTINGS = BenchmarkSettings(handles=8, seed=0, truth_quality="fast",
                             solver=SolverSettings(workers=1))


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def renders(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`datagen render` of the capsule cross: two orthographic 64 x 64 views, all test."""
    root = tmp_path_factory.mktemp("image-benchmark")
    (root / "meshes").mkdir()
    capsule_union().export(root / "meshes" / "capsules.ply")
    run_datagen("render", "--meshes", str(root / "meshes"), "--out", str(root / "data"),
                "--views", "2", "--size", "64", "--projection", "orthographic",
                "--query-points", "500", "--surface-points", "500", "--seed", "1",
                "--split-fractions", "0", "0", "1", "--quiet")
    return root


def test_the_ground_truth_scores_zero_against_itself(scene: Scene, tmp_path: Path) -> None:
    """A perfect reconstruction in the mesh's own frame: the carried ground-truth weights as a
    method score Weight L1 0 and draw (almost) the truth's image; marching cubes of the same
    surface comes close; a method that fails is a counted failure row."""
    mesh = scene.recon.mesh
    truth = TruthScene(mesh, scene.recon.camera, lambda points: points, scene.hidden_colours())

    def itself(recon: Reconstruction):
        return lambda handles: ground_truth_weights(mesh, recon.points[handles], recon.points,
                                                    SETTINGS.solver, tmp_path,
                                                    PRESETS[SETTINGS.truth_quality])

    def broken(recon: Reconstruction):
        raise BaselineFailure("broken", "no weights")

    solvers = {"ground_truth": itself,
               "marching_cubes": lambda recon: marching_cubes_solver(recon, SETTINGS.solver,
                                                                     tmp_path),
               "broken": broken}
    scores = score_view(scene.picture, scene.recon, truth, solvers, SETTINGS, tmp_path)
    l1 = {row["method"]: row["weight_l1"] for row in scores.weight_rows}
    image = {row["method"]: row for row in scores.image_rows}
    assert l1["ground_truth"] == pytest.approx(0.0, abs=1e-9)
    # Measured over three runs (fTetWild's points differ from run to run): IoU 0.993-0.996,
    # PSNR 25.8-27.7 dB (ours draws the input's pixels on the front sheet and the
    # reconstruction behind it, its vertices weighted by the nearest points; the truth draws
    # the mesh, weighted barycentrically); marching cubes (other tet parameters) L1 1.44, IoU
    # above 0.98.
    assert image["ground_truth"]["mask_iou"] > 0.985 and image["ground_truth"]["psnr"] > 23
    assert 0 < l1["marching_cubes"] < 3 and image["marching_cubes"]["mask_iou"] > 0.98
    assert [row["method"] for row in scores.weight_rows if row["error"]] == ["broken"]
    assert image["broken"]["error"] == "broken: no weights"
    table = {row["method"]: row for row in summary_rows(scores.weight_rows, list(solvers))}
    assert table["broken"]["failures"] == 1 and table["broken"]["views"] == 0
    assert table["ground_truth"]["failures"] == 0 and table["ground_truth"]["views"] == 1
    assert scores.figure.truth is not None and scores.figure.deformed["broken"] is None
    assert np.abs(scores.figure.targets - scores.figure.handles).max() > 1.0


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_the_command_writes_table3_and_the_image_check(
        renders: Path, recon_checkpoint: Path, laplacian_checkpoint: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "results"
    assert popout(["image-benchmark", "--shards", str(renders / "data" / "render"),
                   "--meshes", str(renders / "meshes"), "--out", str(out),
                   "--recon", str(recon_checkpoint), "--checkpoint", str(laplacian_checkpoint),
                   "--handles", "8", "--seed", "0", "--resolution", "16",
                   "--truth-quality", "fast", "--bbw-workers", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "| learned |" in printed and "| marching_cubes |" in printed
    table = _read(out / "table3.csv")
    assert [row["method"] for row in table] == ["learned", "marching_cubes"]
    per_view = _read(out / "table3_per_view.csv")
    checks = _read(out / "image_check.csv")
    assert len(per_view) == len(checks) == 4
    # The fresh reconstructor's blob still has a surface on both views (fixed checkpoint).
    for row in table:
        assert row["views"] == "2" and row["failures"] == "0"
        assert np.isfinite(float(row["weight_l1"])) and float(row["weight_l1"]) > 0
    for row in checks:
        assert not row["error"]
        assert all(np.isfinite(float(row[name])) for name in ("mask_iou", "psnr", "ssim"))
    assert (out / "table3.md").read_text().startswith("# Table 3")
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["view-0.png", "view-1.png"]
