"""The deformation benchmark and `popout`: on the shared supervision fixture (shapes without
subjects: random smooth displacements), on two poses of one bent capsule (correspondence
targets), and `popout deform` with a network trained for one step."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh
from scipy import sparse

from pipelines.cli import main as popout
from pipelines.data.index import RowRef, index_shards, spread, spread_shapes
from pipelines.evaluation.baselines import BaselineFailure
from pipelines.evaluation.cache import WeightCache
from pipelines.evaluation.figures import write_figures
from pipelines.evaluation.methods import (
    ATTRIBUTION,
    BASELINES,
    MAIN,
    EnergyMethod,
    SolverSettings,
    attribution_methods,
    ground_truth_method,
    label_oracle_method,
    learned_method,
)
from pipelines.evaluation.protocol import (
    EvalConfig,
    EvalResult,
    correspondence_targets,
    evaluate,
)
from pipelines.evaluation.shapes import EvalShape, load_shape, read_surface
from pipelines.evaluation.tables import write_tables
from pipelines.inference.predict import InferenceSettings, inference_settings
from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.training.cli import main as train
from schemas.engines import LocalEngine
from tests.conftest import run_datagen
from tests.fixtures.pictures import pixels, saturated

BASELINE = "nmlap"
SETTINGS = SolverSettings()
CAPSULE_HALF_LENGTH = 0.7
POSE_BENDS = (0.0, 0.9)
POSE_SCALES = (1.0, 1.3)
OFFSET = np.array([0.3, 0.0, 1.0])


def bend(vertices: np.ndarray, angle: float, scale: float) -> np.ndarray:
    """Bend a capsule along z (long axis) by `angle` radians over its length, then scale:
    a smooth map of space, so it says where any point of the rest pose goes."""
    x, y, z = vertices.T
    if angle == 0:
        return vertices * scale
    radius = 2 * CAPSULE_HALF_LENGTH / angle
    theta = z / radius
    return np.stack([radius - (radius - x) * np.cos(theta), y,
                     (radius - x) * np.sin(theta)], axis=1) * scale


@pytest.fixture(scope="module")
def pose_pair_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Supervision shards of two poses of one subject (same topology), all in the test split."""
    root = tmp_path_factory.mktemp("poses")
    meshes = root / "meshes"
    meshes.mkdir()
    capsule = trimesh.creation.capsule(height=2 * CAPSULE_HALF_LENGTH - 0.5, radius=0.25,
                                       count=[12, 12])
    # Small triangles, so that a surface point carried linearly across a triangle follows the
    # bend closely.
    rest = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(capsule.vertices, capsule.faces,
                                                             max_edge=0.2))
    rows = []
    for p, (angle, scale) in enumerate(zip(POSE_BENDS, POSE_SCALES, strict=True)):
        posed = trimesh.Trimesh(bend(np.asarray(rest.vertices), angle, scale) + OFFSET,
                                rest.faces, process=False)
        posed.export(meshes / f"bar-{p}.ply")
        rows.append({"file": f"bar-{p}.ply", "subject": "bar", "pose": f"pose-{p:02d}",
                     "topology": "capsule-12"})
    pq.write_table(pa.Table.from_pylist(rows), meshes / "metadata.parquet")
    run_datagen("supervise", "--meshes", str(meshes), "--out", str(root / "data"),
                "--quality", "fast", "--split-fractions", "0", "0", "1", "--quiet")
    return root / "data" / "supervision"


@pytest.fixture(scope="module")
def family_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Supervision shards of four shapes of two shape families, split by family, all test."""
    root = tmp_path_factory.mktemp("families")
    meshes = root / "meshes"
    meshes.mkdir()
    shapes = {"bars": lambda i: trimesh.creation.capsule(height=1.0 + 0.3 * i, radius=0.25,
                                                          count=[10, 10]),
              "blocks": lambda i: trimesh.creation.box((1.0, 0.5 + 0.2 * i, 0.4))}
    rows = []
    for family, make in shapes.items():
        for i in range(2):
            subject = f"{family}-{i}"
            make(i).export(meshes / f"{subject}.ply")
            rows.append({"file": f"{subject}.ply", "family": family, "subject": subject,
                         "pose": "pose-00", "topology": subject})
    pq.write_table(pa.Table.from_pylist(rows), meshes / "metadata.parquet")
    run_datagen("supervise", "--meshes", str(meshes), "--out", str(root / "data"),
                "--quality", "fast", "--split-by", "family", "--split-fractions", "0", "0", "1",
                "--quiet")
    return root / "data" / "supervision"


@pytest.fixture(scope="module")
def checkpoint(supervision_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny network trained for one step by the `train` command's entry point."""
    run = tmp_path_factory.mktemp("run")
    assert train([
        "--shards", str(supervision_dir), "--out", str(run), "--config", "small",
        "--channels", "16,16", "--blocks", "1,1", "--head-widths", "16,16", "--epochs", "1",
        "--max-steps", "1", "--no-progress"]) == 0
    return run / "last.pt"


# Weight L1 (x100, 8 handles) of the stored labels assembled by the inference code, over the
# five fixture shapes of three fixture builds (fTetWild differs run to run): mean 0.12-0.27 and
# max 0.55 with the mutual rule, mean 0.08-0.11 and max 0.19 with union. A broken convention
# scores far above: labels shifted to the wrong pairs mean 1.6-2.1 (min 1.2), a constant inverse
# mass mean 3.8-4.4 (min 0.72).
ORACLE_MEAN_BOUND = 0.5
ORACLE_UNION_MAX_BOUND = 0.5


@pytest.mark.parametrize("rule", ["mutual", "union"])
def test_stored_labels_through_the_inference_code_reach_the_reference(
        supervision_dir: Path, rule: str) -> None:
    config = EvalConfig(handle_counts=(8,), deformations=1, seed=3)
    methods = {"ground_truth": ground_truth_method(), "oracle": label_oracle_method(rule)}
    scores = []
    for split in ("train", "val", "test"):
        result = evaluate(supervision_dir, methods, dataclasses.replace(config, split=split),
                          progress=False)
        assert not result.failures
        scores += [r["weight_l1"] for r in result.records if r["method"] == "oracle"]
    assert len(scores) == 5
    assert np.mean(scores) < ORACLE_MEAN_BOUND
    if rule == "union":
        assert max(scores) < ORACLE_UNION_MAX_BOUND


def test_methods_are_tabled(supervision_dir: Path, tmp_path: Path) -> None:
    config = EvalConfig(handle_counts=(8, 16), deformations=2, seed=3)
    methods = {"oracle": label_oracle_method(), BASELINE: BASELINES[BASELINE](SETTINGS)}
    result = evaluate(supervision_dir, methods, config, progress=False)
    test_rows = list(index_shards(supervision_dir, "test").refs)
    assert result.shapes == [r.mesh_id for r in test_rows]
    assert not result.failures
    oracle = [r for r in result.records if r["method"] == "oracle"]
    assert len(oracle) == len(test_rows) * 2 * 2
    assert {r["target"] for r in oracle} == {"random-0", "random-1"}
    baseline = [r for r in result.records if r["method"] == BASELINE]
    assert len(baseline) == len(oracle)
    assert all(r["weight_l1"] > 0 and r["hausdorff"] >= r["chamfer"] > 0 for r in baseline)

    paths = write_tables(result, tmp_path)
    report = paths["report.md"].read_text()
    lines = report.splitlines()
    headers = [i for i, line in enumerate(lines) if line.startswith("| Method")]
    assert len(headers) == 2  # the main comparison, then the attribution rows
    assert lines[headers[0]].split(" | ")[1:4] == ["Weight L1 (x100) h=8",
                                                   "Weight L1 (x100) h=16", "Chamfer h=8"]
    assert lines[headers[0] + 2].split(" | ")[0] == f"| {BASELINE}"
    assert lines[headers[1] + 2].split(" | ")[0] == "| oracle"
    assert "**Hausdorff**" in report
    assert f"- **{BASELINE}**: the evaluated points" in report
    assert "- **oracle**: ground-truth labels at the KNN pairs (union rule)" in report
    with paths["table.csv"].open() as handle:
        table = list(csv.DictReader(handle))
    assert [row["method"] for row in table] == [BASELINE]
    assert {"weight_l1_8", "chamfer_16", "hausdorff_16", "failures_8", "seconds_16",
            "shapes_8"} <= set(table[0])
    with paths["attribution.csv"].open() as handle:
        assert [row["method"] for row in csv.DictReader(handle)] == ["oracle"]
    with paths["per_shape.csv"].open() as handle:
        per_shape = list(csv.DictReader(handle))
    assert len(per_shape) == len(test_rows) * 2 * 2
    assert {row["deformations"] for row in per_shape} == {"2"}


def test_the_shape_family_breakdown_adds_up_to_the_main_table(family_dir: Path,
                                                              tmp_path: Path) -> None:
    """Rows split by family carry their family into the report: one breakdown row per family,
    whose shape-weighted mean is the main table's."""
    config = EvalConfig(handle_counts=(4,), deformations=1, seed=0)
    result = evaluate(family_dir, {BASELINE: BASELINES[BASELINE](SETTINGS)}, config,
                      progress=False)
    assert not result.failures
    paths = write_tables(result, tmp_path)
    with paths["table.csv"].open() as handle:
        main = next(csv.DictReader(handle))
    with paths["breakdown.csv"].open() as handle:
        families = [r for r in csv.DictReader(handle) if r["subset"].startswith("shape_family")]
    assert [r["subset"] for r in families] == ["shape_family=bars", "shape_family=blocks"]
    shapes = [int(r["shapes_4"]) for r in families]
    assert shapes == [2, 2] and int(main["shapes_4"]) == 4
    pooled = sum(float(r["weight_l1_4"]) * n for r, n in zip(families, shapes, strict=True))
    assert pooled / sum(shapes) == pytest.approx(float(main["weight_l1_4"]))
    with paths["per_shape.csv"].open() as handle:
        assert {r["shape_family"] for r in csv.DictReader(handle)} == {"bars", "blocks"}
    bars = evaluate(family_dir, {BASELINE: BASELINES[BASELINE](SETTINGS)},
                    dataclasses.replace(config, families=("bars",)), progress=False)
    assert bars.shapes == ["bars-0", "bars-1"]
    with pytest.raises(ValueError, match="no 'test' rows of the families robots .its "
                                         "families: bars, blocks"):
        evaluate(family_dir, {}, dataclasses.replace(config, families=("robots",)),
                 progress=False)


def test_main_methods_see_only_the_points(supervision_dir: Path) -> None:
    seen: dict[str, EvalShape] = {}

    def spy(group: str) -> EnergyMethod:
        def energy(shape: EvalShape) -> sparse.csr_array:
            seen[group] = shape
            return ground_truth_method().energy(load_shape(next(iter(index_shards(
                supervision_dir, "test").refs))))
        return EnergyMethod(energy, group=group)

    methods = {"main": spy(MAIN), "oracle": spy(ATTRIBUTION)}
    evaluate(supervision_dir, methods, EvalConfig(handle_counts=(8,), deformations=1),
             progress=False)
    main = seen[MAIN]
    assert main.points is not None and len(main.points) > 8
    assert main.L is None and main.mass is None and main.surface is None and main.ref is None
    assert seen[ATTRIBUTION].surface is not None and seen[ATTRIBUTION].L is not None


def test_failing_method_is_counted(supervision_dir: Path, tmp_path: Path) -> None:
    # A zero energy matrix leaves the free points undetermined: the weight solve must fail.
    def zero_energy(shape: EvalShape) -> sparse.csr_array:
        return sparse.csr_array((len(shape.points), len(shape.points)))

    config = EvalConfig(handle_counts=(8,), deformations=1)
    methods = {"zero": EnergyMethod(zero_energy), BASELINE: BASELINES[BASELINE](SETTINGS)}
    result = evaluate(supervision_dir, methods, config, progress=False)
    n_shapes = len(result.shapes)
    assert [f["method"] for f in result.failures] == ["zero"] * n_shapes
    assert {r["method"] for r in result.records} == {BASELINE}
    paths = write_tables(result, tmp_path)
    with paths["table.csv"].open() as handle:
        table = {row["method"]: row for row in csv.DictReader(handle)}
    assert table["zero"]["failures_8"] == str(n_shapes)
    assert table["zero"]["shapes_8"] == "0"
    assert table[BASELINE]["failures_8"] == "0"
    with paths["failures.csv"].open() as handle:
        assert len(list(csv.DictReader(handle))) == n_shapes


def test_cached_baseline_weights_are_reused(supervision_dir: Path, tmp_path: Path) -> None:
    calls = {"cached": 0, "network": 0}
    nmlap_energy = BASELINES[BASELINE](SETTINGS).energy

    def counted(name: str, cacheable: bool) -> EnergyMethod:
        def energy(shape: EvalShape) -> sparse.csr_array:
            calls[name] += 1
            return nmlap_energy(shape)
        return EnergyMethod(energy, cacheable=cacheable)

    methods = {"cached": counted("cached", True), "network": counted("network", False)}
    config = EvalConfig(handle_counts=(8, 16), deformations=1)
    cache = WeightCache(tmp_path / "cache")
    first = evaluate(supervision_dir, methods, config, progress=False, cache=cache)
    n_shapes = len(first.shapes)
    assert calls == {"cached": n_shapes, "network": n_shapes}
    entries = sorted((tmp_path / "cache" / "cached").glob("*.npz"))
    assert len(entries) == 2 * n_shapes
    again = evaluate(supervision_dir, methods, config, progress=False, cache=cache)
    assert calls == {"cached": n_shapes, "network": 2 * n_shapes}
    assert [r["weight_l1"] for r in again.records] == [r["weight_l1"] for r in first.records]
    assert [r["seconds"] for r in again.records if r["method"] == "cached"] == \
        [r["seconds"] for r in first.records if r["method"] == "cached"]
    # Other handles miss the cache; a damaged entry is recomputed, not trusted.
    evaluate(supervision_dir, methods, dataclasses.replace(config, seed=1), progress=False,
             cache=cache)
    assert calls["cached"] == 2 * n_shapes
    entries[0].write_bytes(b"partial")
    evaluate(supervision_dir, methods, config, progress=False, cache=cache)
    assert calls["cached"] == 2 * n_shapes + 1
    # A method whose cache settings changed (another input, another normal orientation) misses.
    changed = {"cached": dataclasses.replace(methods["cached"], given="the points, resampled")}
    evaluate(supervision_dir, changed, config, progress=False, cache=cache)
    assert calls["cached"] == 3 * n_shapes + 1


def test_cached_baseline_failures_are_reported_again_not_rerun(supervision_dir: Path,
                                                              tmp_path: Path) -> None:
    calls = {"failing": 0}

    def failing(shape: EvalShape) -> sparse.csr_array:
        calls["failing"] += 1
        raise BaselineFailure("failing", "fTetWild timed out after 300 s")

    methods = {"failing": EnergyMethod(failing, cacheable=True)}
    config = EvalConfig(handle_counts=(8, 16), deformations=1)
    cache = WeightCache(tmp_path / "cache")
    first = evaluate(supervision_dir, methods, config, progress=False, cache=cache)
    n_shapes = len(first.shapes)
    assert calls["failing"] == n_shapes and len(first.failures) == 2 * n_shapes
    again = evaluate(supervision_dir, methods, config, progress=False, cache=cache)
    assert calls["failing"] == n_shapes
    assert again.failures == first.failures
    evaluate(supervision_dir, methods, config, progress=False,
             cache=WeightCache(tmp_path / "cache", retry_failures=True))
    assert calls["failing"] == 2 * n_shapes


def test_max_shapes_spreads_over_the_split() -> None:
    refs = list(range(10))
    assert spread(refs, 3) == [0, 4, 9]  # type: ignore[arg-type]
    assert spread(refs, None) == refs and spread(refs, 12) == refs  # type: ignore[arg-type]


def test_max_shapes_picks_the_same_shapes_in_any_shard_order() -> None:
    rows = [RowRef(f"part-{i % 3}.parquet", 0, i, f"s{i}", f"subject-{i // 4:02d}/pose-{i % 4:02d}",
                   f"subject-{i // 4:02d}", f"pose-{i % 4:02d}", "body", 100) for i in range(12)]
    order = np.random.default_rng(0).permutation(12)
    chosen = [r.mesh_id for r in spread_shapes([rows[i] for i in order], 4)]
    assert chosen == [r.mesh_id for r in spread_shapes(rows, 4)]
    assert chosen == ["subject-00/pose-00", "subject-01/pose-00", "subject-01/pose-03",
                      "subject-02/pose-03"]
    assert chosen != [r.mesh_id for r in spread([rows[i] for i in order], 4)]


def test_correspondence_targets_follow_the_other_pose(pose_pair_dir: Path) -> None:
    refs = list(index_shards(pose_pair_dir, "test").refs)
    assert [r.pose for r in refs] == ["pose-00", "pose-01"]
    rest = load_shape(refs[0])
    other = read_surface(refs[1])
    surface = trimesh.Trimesh(rest.surface.vertices, rest.surface.faces, process=False)
    distance = np.abs(trimesh.proximity.signed_distance(surface, rest.points))
    near_surface = rest.points[distance < 0.01][::7]
    targets = correspondence_targets(rest.surface, other, near_surface)

    # In world units the rest pose is the capsule moved by OFFSET; the other pose bends it.
    world = near_surface * rest.surface.scale + rest.surface.center
    expected = bend((world - OFFSET) / POSE_SCALES[0], POSE_BENDS[1], POSE_SCALES[1]) + OFFSET
    found = targets * rest.surface.scale + rest.surface.center
    assert np.abs(expected - world).max() > 0.2
    assert np.abs(found - expected).max() < 0.01
    same = correspondence_targets(rest.surface, rest.surface, near_surface)
    assert np.allclose(same, near_surface)


def test_pose_targets_in_the_benchmark(pose_pair_dir: Path, tmp_path: Path) -> None:
    config = EvalConfig(handle_counts=(8,), deformations=4, detail_shapes=1)
    result = evaluate(pose_pair_dir, {"ground_truth": ground_truth_method()}, config,
                      progress=False)
    targets = {(r["mesh_id"], r["target"]) for r in result.records}
    assert targets == {("bar-0", "pose:pose-01"), ("bar-1", "pose:pose-00")}
    figures = write_figures(result, tmp_path)
    assert [p.name for p in figures] == ["bar-0_h8_weights.png", "bar-0_h8_deformed.png"]
    # The weights are drawn with a colour map (~7k coloured pixels), the deformed points in
    # colour over grey rest points (~1.9k); an empty or failed plot has none.
    assert saturated(pixels(figures[0])) > 1500 and saturated(pixels(figures[1])) > 400


def test_popout_evaluate_end_to_end(supervision_dir: Path, checkpoint: Path,
                                    tmp_path: Path) -> None:
    out = tmp_path / "report"
    assert popout(["evaluate", "--shards", str(supervision_dir), "--checkpoint",
                   str(checkpoint), "--handles", "8", "--methods", "learned", BASELINE,
                   "poisson", "--oracle-surface", "--attribution", "--deformations", "2",
                   "--out", str(out), "--quiet"]) == 0
    for name in ("report.md", "table.csv", "per_shape.csv", "failures.csv",
                 "oracle_surface.csv", "attribution.csv"):
        assert (out / name).is_file()
    assert sorted(p.suffix for p in (out / "figures").iterdir()) == [".png", ".png"]

    def methods(name: str) -> list[str]:
        with (out / name).open() as handle:
            return [row["method"] for row in csv.DictReader(handle)]

    assert methods("table.csv") == ["learned", BASELINE, "poisson"]
    assert methods("oracle_surface.csv") == ["poisson@surface"]
    assert methods("attribution.csv") == ["labels", "learned_L+true_M", "true_L+learned_M"]
    report = (out / "report.md").read_text()
    assert "- **poisson@surface**: the exact input surface's vertices" in report


def test_worker_processes_give_the_in_process_records(supervision_dir: Path,
                                                     checkpoint: Path) -> None:
    """Every kind of method pickles into the pool's spawned workers, and the shapes come back
    scored as in one process."""
    config = EvalConfig(handle_counts=(8,), deformations=1, seed=5)
    methods = {"learned": learned_method(checkpoint, settings=SETTINGS),
               BASELINE: BASELINES[BASELINE](SETTINGS),
               **attribution_methods(checkpoint, settings=SETTINGS)}
    alone = evaluate(supervision_dir, methods, config, progress=False)
    pooled = evaluate(supervision_dir, methods, config, progress=False,
                      engine=LocalEngine(workers=2))
    assert not alone.failures and not pooled.failures
    assert len(pooled.records) == len(alone.records) > 0

    def keys(result: EvalResult) -> list[tuple[str, str]]:
        return [(r["mesh_id"], r["method"]) for r in result.records]

    assert keys(pooled) == keys(alone)
    np.testing.assert_allclose([r["weight_l1"] for r in pooled.records],
                               [r["weight_l1"] for r in alone.records], rtol=1e-6)


def test_popout_calibrate_stores_the_threshold_chosen_on_validation(
        supervision_dir: Path, checkpoint: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    calibrated = tmp_path / "best.pt"
    shutil.copy(checkpoint, calibrated)
    assert inference_settings(calibrated) == InferenceSettings()
    assert popout(["calibrate", "--shards", str(supervision_dir), "--checkpoint",
                   str(calibrated), "--handles", "8", "--thresholds", "0", "0.5",
                   "--floors", "0", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "threshold 0, forest floor 0: Weight L1" in printed
    assert "threshold 0.5, forest floor 1: Weight L1" in printed
    chosen = inference_settings(calibrated)
    table = json.loads(load_checkpoint(calibrated)["calibration"])
    assert sorted((row["threshold"], row["forest_floor"]) for row in table) == [
        (0.0, 0.0), (0.0, 1.0), (0.5, 0.0), (0.5, 1.0)]
    lowest = min((row for row in table if row["failures"] == 0),
                 key=lambda row: (row["weight_l1"], row["forest_floor"], row["threshold"]))
    assert chosen.rule == "union" and chosen.edge_threshold == lowest["threshold"]
    assert chosen.forest_floor == lowest["forest_floor"]
    assert (f"edge threshold {chosen.edge_threshold:g}, forest floor {chosen.forest_floor:g}"
            in printed)
    with pytest.raises(SystemExit):  # argparse refuses the test split
        popout(["calibrate", "--shards", str(supervision_dir), "--checkpoint", str(calibrated),
                "--split", "test"])
    # A network trained on a mix is calibrated on the validation rows of every folder: here
    # the fixture's and a copy whose shapes are renamed.
    copy = tmp_path / "copy"
    copy.mkdir()
    for shard in supervision_dir.glob("*.parquet"):
        rows = pq.read_table(shard)
        for name in ("sample_id", "mesh_id"):
            column = rows.schema.get_field_index(name)
            renamed = pa.array([f"{v}-copy" for v in rows[name].to_pylist()])
            rows = rows.set_column(column, rows.schema.field(column), renamed)
        pq.write_table(rows, copy / shard.name)
    # It also chooses how many turns about the up axis the prediction is averaged over.
    assert popout(["calibrate", "--shards", str(supervision_dir), str(copy), "--checkpoint",
                   str(calibrated), "--handles", "8", "--thresholds", "0", "--floors", "1",
                   "--rotations", "1", "3", "--quiet"]) == 0
    mixed = json.loads(load_checkpoint(calibrated)["calibration"])
    assert mixed[0]["shapes"] == 2 * table[0]["shapes"]
    assert [row["rotations"] for row in mixed] == [1, 3]
    assert mixed[0]["weight_l1"] != mixed[1]["weight_l1"]
    best = min(mixed, key=lambda row: (row["weight_l1"], row["rotations"]))
    assert inference_settings(calibrated).rotations == best["rotations"]


def test_popout_evaluate_bad_arguments(supervision_dir: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    base = ["evaluate", "--shards", str(supervision_dir), "--out", str(tmp_path / "r")]
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    cases = [
        (base + ["--methods", "learned"], "method 'learned' and --attribution need"),
        (base + ["--attribution"], "method 'learned' and --attribution need"),
        (base + ["--methods", "learned", "--checkpoint", str(corrupt)],
         "is not a readable Laplacian-network checkpoint"),
        (base + ["--methods", "nope"], "unknown methods ['nope']"),
        (base + ["--max-shapes", "0"], "--max-shapes must be at least 1"),
        (base + ["--bbw-workers", "0"], "--bbw-workers must be at least 1"),
        (base + ["--retry-failures"], "--retry-failures needs --cache"),
        (["evaluate", "--shards", str(tmp_path / "none"), "--out", str(tmp_path / "r"),
          "--methods", BASELINE], "does not exist"),
    ]
    for args, message in cases:
        assert popout(args) == 2
        error = capsys.readouterr().err
        assert error.startswith("error: ") and message in error and error.count("\n") == 1
    assert not (tmp_path / "r").exists()


def _write_inputs(folder: Path, points: np.ndarray, handles: list[int],
                  targets: np.ndarray) -> list[Path]:
    trimesh.PointCloud(points).export(folder / "in.ply")
    (folder / "handles.txt").write_text("".join(f"{i}\n" for i in handles))
    (folder / "targets.txt").write_text("".join(" ".join(map(str, t)) + "\n" for t in targets))
    return [folder / "in.ply", folder / "handles.txt", folder / "targets.txt"]


def _deform_args(files: list[Path], checkpoint: Path, out: Path) -> list[str]:
    return ["deform", "--points", str(files[0]), "--handles", str(files[1]), "--targets",
            str(files[2]), "--checkpoint", str(checkpoint), "--out", str(out)]


def test_popout_deform_end_to_end(supervision_dir: Path, checkpoint: Path,
                                  tmp_path: Path) -> None:
    points = load_shape(list(index_shards(supervision_dir, "test").refs)[0]).points * 2.0 + 5.0
    handles = [0, 40, 80, 120]
    moved = points[handles] + np.array([[0.3, 0, 0], [0, 0.2, 0], [0, 0, 0], [0.1, 0.1, 0.1]])
    files = _write_inputs(tmp_path, points, handles, moved)
    out, weights_out = tmp_path / "out.ply", tmp_path / "w.npy"
    args = _deform_args(files, checkpoint, out) + ["--weights-out", str(weights_out)]
    assert popout(args) == 0
    deformed = np.asarray(trimesh.load(out).vertices)
    weights = np.load(weights_out)
    assert deformed.shape == points.shape and weights.shape == (len(points), len(handles))
    assert np.allclose(weights.sum(axis=1), 1.0)
    assert np.allclose(deformed[handles], moved, atol=1e-5)

    # The same translation on every handle moves every point by it (partition of unity).
    files = _write_inputs(tmp_path, points, handles, points[handles] + [0.5, -0.25, 1.0])
    assert popout(_deform_args(files, checkpoint, out)) == 0
    assert np.allclose(np.asarray(trimesh.load(out).vertices), points + [0.5, -0.25, 1.0],
                       atol=1e-5)

    # Handles given as positions snap to the nearest points: the same weights as indices.
    (tmp_path / "positions.txt").write_text(
        "".join(" ".join(map(str, p + 1e-4)) + "\n" for p in points[handles]))
    snapped_weights = tmp_path / "w2.npy"
    assert popout(_deform_args([files[0], tmp_path / "positions.txt", files[2]], checkpoint,
                               out) + ["--weights-out", str(snapped_weights)]) == 0
    assert np.array_equal(np.load(snapped_weights), weights)

    # One rigid motion (12 numbers per line: a 3x4 [R | t]) on every handle moves the whole
    # cloud rigidly.
    rotation = trimesh.transformations.rotation_matrix(0.7, [0, 0, 1])[:3, :3]
    shift = np.array([1.0, -2.0, 0.5])
    motion = np.hstack([rotation, shift[:, None]]).ravel()
    files = _write_inputs(tmp_path, points, handles, np.tile(motion, (len(handles), 1)))
    assert popout(_deform_args(files, checkpoint, out)) == 0
    assert np.allclose(np.asarray(trimesh.load(out).vertices), points @ rotation.T + shift,
                       atol=1e-4)


def test_popout_deform_bad_files(checkpoint: Path, tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    points = trimesh.creation.icosphere(subdivisions=2).vertices
    ply, handles, targets = _write_inputs(tmp_path, points, [0, 5], np.zeros((2, 3)))
    for name, text in {"far.txt": "0\n999\n", "same.txt": "3\n3\n",
                       "three.txt": "0 0 0\n1 1 1\n2 2 2\n",
                       "four.txt": "0 0 0 1\n1 1 1 1\n"}.items():
        (tmp_path / name).write_text(text)
    out = tmp_path / "out.ply"
    cases = [
        ([tmp_path / "none.ply", handles, targets], checkpoint, "does not exist"),
        ([ply, tmp_path / "missing.txt", targets], checkpoint, "does not exist"),
        ([ply, tmp_path / "far.txt", targets], checkpoint, "index 999 is outside the 162"),
        ([ply, tmp_path / "same.txt", targets], checkpoint, "two handles are the same point"),
        ([ply, handles, tmp_path / "three.txt"], checkpoint, "has 3 lines but there are 2"),
        ([ply, handles, tmp_path / "four.txt"], checkpoint, "3x4 affine"),
        ([ply, handles, targets], tmp_path / "none.pt", "checkpoint"),
    ]
    for files, model, message in cases:
        assert popout(_deform_args(files, model, out)) == 2
        error = capsys.readouterr().err
        assert error.startswith("error: ") and message in error and error.count("\n") == 1
    assert not out.exists()


def test_popout_ablation_tables_each_variant_on_the_same_shapes(
        supervision_dir: Path, checkpoint: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ablation"
    assert popout(["ablation", "--shards", str(supervision_dir), "--checkpoint",
                   f"ours={checkpoint}", "--checkpoint", f"again={checkpoint}", "--handles", "8",
                   "--deformations", "1", "--out", str(out), "--quiet"]) == 0
    with (out / "ablation.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [row["method"] for row in rows] == ["ours", "again"]
    # The same network twice: the same weights on the same shapes and handles.
    assert rows[0]["weight_l1_8"] == rows[1]["weight_l1_8"]
    assert float(rows[0]["weight_l1_8"]) > 0
    assert "Table 4" in (out / "ablation.md").read_text()
    assert popout(["ablation", "--shards", str(supervision_dir), "--checkpoint",
                   f"x={checkpoint}", "--checkpoint", f"x={checkpoint}", "--out",
                   str(tmp_path / "bad")]) == 2
    assert "its own label" in capsys.readouterr().err
