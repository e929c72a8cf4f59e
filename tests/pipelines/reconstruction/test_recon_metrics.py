"""Reconstruction metrics on shapes with known answers, and `popout recon-eval`."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import trimesh

from pipelines.cli import main as popout
from pipelines.reconstruction.metrics import occupancy_iou, reconstruction_metrics


def _sphere(radius: float) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=5, radius=radius)


def test_metrics_of_concentric_spheres_match_their_closed_forms() -> None:
    rng = np.random.default_rng(0)
    queries = rng.uniform(-1.2, 1.2, (20000, 3))
    truth = np.linalg.norm(queries, axis=1) < 1.0
    same = reconstruction_metrics(_sphere(1.0), _sphere(1.0), queries, truth,
                                  np.random.default_rng(1), samples=4000)
    assert same["chamfer"] < 1e-3 and same["p2s"] < 1e-3 and same["iou"] > 0.99
    grown = reconstruction_metrics(_sphere(1.1), _sphere(1.0), queries, truth,
                                   np.random.default_rng(1), samples=4000)
    assert grown["p2s"] == pytest.approx(0.1, abs=3e-3)
    assert grown["chamfer"] == pytest.approx(0.1, abs=3e-3)
    assert grown["iou"] == pytest.approx(1 / 1.1 ** 3, abs=0.02)
    assert occupancy_iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0


def test_recon_eval_scores_every_test_view(recon_data, render_dir, trained, trained_layers,
                                           tmp_path, capsys) -> None:
    out = tmp_path / "results"
    assert popout(["recon-eval", "--shards", str(render_dir), "--meshes",
                   str(recon_data / "meshes"), "--recon", str(trained_layers), "--out",
                   str(out), "--floor", "--oracle", "--quiet"]) == 0
    with open(out / "recon_summary.csv", newline="") as handle:
        summary = {r["method"]: r for r in csv.DictReader(handle)}
    assert set(summary) == {"layers", "inflated_silhouette", "true_layers"}
    # The box's own layers meshed on the 32-pixel output grid: within a few voxels of it, with
    # its depth, and far nearer than the tiny network or the floor.
    oracle = summary["true_layers"]
    assert float(oracle["chamfer_mean"]) < 0.5 * min(
        float(summary[m]["chamfer_mean"]) for m in ("layers", "inflated_silhouette"))
    assert abs(float(oracle["depth_extent_max_abs"])) < 0.1
    # A box seen face-on inflated by its distance transform is a pyramid-like slab: it gets
    # the depth wrong, by a measurable amount.
    assert float(summary["inflated_silhouette"]["depth_extent_max_abs"]) > 0.05
    assert popout(["recon-eval", "--shards", str(render_dir), "--meshes",
                   str(recon_data / "meshes"), "--recon", str(trained), "--out", str(out),
                   "--resolution", "24", "--quiet"]) == 0
    with open(out / "recon_per_view.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3 and {r["mesh_id"] for r in rows} == {"box"}
    assert {r["method"] for r in rows} == {"pifu"}
    scored = [r for r in rows if not r["error"]]
    assert all(0 <= float(r["iou"]) <= 1 and float(r["chamfer"]) > 0 for r in scored)
    assert (out / "recon_summary.csv").is_file()
    assert (out / "recon_views.png").stat().st_size > 1000
    assert "pifu: 3 test views" in capsys.readouterr().out
    level = sorted(abs(float(r["elevation_deg"])) for r in rows)[0]
    assert popout(["recon-eval", "--shards", str(render_dir), "--meshes",
                   str(recon_data / "meshes"), "--recon", str(trained), "--out", str(out),
                   "--resolution", "24", "--max-elevation", str(level + 1e-6),
                   "--figure-views", "0", "--quiet"]) == 0
    assert "pifu: 1 test views" in capsys.readouterr().out
    assert popout(["recon-eval", "--shards", str(render_dir), "--meshes", str(tmp_path),
                   "--recon", str(trained), "--out", str(out), "--quiet"]) == 2
    assert "ground-truth mesh" in capsys.readouterr().err
