"""`train recon`: exact resumption, the metrics log, one-line errors, and the `train`
subcommands (no subcommand still trains the Laplacian network)."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from torch.nn import functional
from torch.utils.data import DataLoader

from pipelines.reconstruction.checkpoints import load_recon_checkpoint
from pipelines.reconstruction.data import PointDraws, PointExamples, ReconStream, index_views
from pipelines.reconstruction.layer_targets import LayerExamples
from pipelines.reconstruction.loop import RECIPES, RUN_LOG_FIELDS, TIMING_LOG_FIELDS, train_recon
from pipelines.reconstruction.reconstruct import load_reconstructor
from pipelines.training.cli import main
from schemas.io import SchemaError
from tests.fixtures.state_dicts import weight_distance
from tests.pipelines.reconstruction.conftest import (
    QUIET,
    TINY_LAYERED,
    TINY_LAYERED_TRAINING,
    TINY_MODEL,
    TINY_TRAINING,
)


def _rows(run):
    with open(run / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("configs", [(TINY_MODEL, TINY_TRAINING),
                                     (TINY_LAYERED, TINY_LAYERED_TRAINING)],
                         ids=["pifu", "layers"])
def test_resumed_run_ends_with_the_same_weights_as_an_uninterrupted_one(render_dir, tmp_path,
                                                                        configs) -> None:
    whole, pieces = tmp_path / "whole", tmp_path / "pieces"
    model, training = configs
    train_recon(render_dir, whole, model, training, QUIET)
    first = train_recon(render_dir, pieces, model, training,
                        dataclasses.replace(QUIET, max_steps=3))
    assert first.stopped_early and first.progress.global_step == 3
    train_recon(render_dir, pieces, model, training, dataclasses.replace(QUIET, resume=True))
    a, b = (load_recon_checkpoint(run / "last.pt")["model"] for run in (whole, pieces))
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [r["loss"] for r in _rows(whole)] == [r["loss"] for r in _rows(pieces)]
    terms = RECIPES[type(model)].terms
    assert tuple(_rows(whole)[0]) == (*RUN_LOG_FIELDS, *terms, *TIMING_LOG_FIELDS)
    assert {r["phase"] for r in _rows(whole)} == {"train", "val"}
    assert (whole / "best.pt").is_file()


def test_batches_depend_on_seed_and_epoch_not_on_workers(render_dir) -> None:
    draws = PointDraws(64, 16, 0.01, crop_jitter=0.1)
    first, second = (ReconStream(render_dir, "train", PointExamples(64, 0.2, draws), 2, seed=4)
                     for _ in range(2))
    first.set_epoch(1)
    second.set_epoch(1, skip_batches=2)
    batches = list(first)
    resumed = list(second)
    assert len(batches) == first.batches_per_epoch() == len(resumed) + 2
    assert torch.equal(batches[2].points, resumed[0].points)
    assert torch.equal(batches[2].images, resumed[0].images)
    assert batches[0].images.shape == (2, 4, 64, 64)
    in_workers = list(DataLoader(first, batch_size=None, num_workers=1))
    assert all(torch.equal(a.points, b.points) and torch.equal(a.images, b.images)
               for a, b in zip(batches, in_workers, strict=True))
    assert set(torch.unique(batches[0].occupancy).tolist()) == {0.0, 1.0}


def test_train_recon_command_trains_resumes_and_refuses_a_corrupt_checkpoint(
        render_dir, tmp_path, capsys) -> None:
    run = tmp_path / "run"
    flags = ["recon", "--model", "pifu", "--shards", str(render_dir), "--out", str(run),
             "--config", "cpu",
             "--image-size", "64", "--channels", "8", "--feature-dim", "8", "--mlp-widths",
             "16", "--query-points", "64", "--surface-points", "16", "--batch-size", "3",
             "--epochs", "1", "--no-progress"]
    assert main([*flags, "--max-steps", "1"]) == 0
    state = load_recon_checkpoint(run / "last.pt")
    assert state["progress"]["global_step"] == 1
    state["model"].pop(next(iter(state["model"])))  # weights of another model version
    torch.save(state, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="do not fit") as caught:
        load_reconstructor(tmp_path / "other.pt")
    assert "\n" not in str(caught.value)
    assert main(["recon", "--model", "pifu", "--shards", str(render_dir), "--out", str(run),
                 "--resume", "--no-progress"]) == 0
    assert "1 epochs" in capsys.readouterr().out
    # The default model is the layered one: resuming a PIFu run without --model says so.
    assert main(["recon", "--shards", str(render_dir), "--out", str(run), "--resume",
                 "--no-progress"]) == 2
    error = capsys.readouterr().err.strip()
    assert "is a 'pifu' reconstructor run; resume it with --model pifu" in error
    assert "\n" not in error
    (run / "last.pt").write_bytes(b"not a checkpoint")
    assert main([*flags, "--resume"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("train recon: error:") and "not a readable" in error
    assert "\n" not in error
    with pytest.raises(ValueError, match="not a readable reconstructor checkpoint"):
        load_reconstructor(run / "last.pt")
    assert main(["recon", "--model", "pifu", "--shards", str(tmp_path), "--out",
                 str(tmp_path / "x"), "--config", "cpu"]) == 2
    assert "no render shards" in capsys.readouterr().err


def test_train_laplacian_is_train_without_a_subcommand(supervision_dir, tmp_path) -> None:
    flags = ["--shards", str(supervision_dir), "--config", "small", "--max-steps", "1",
             "--no-progress", "--threads", "1"]
    assert main(["laplacian", "--out", str(tmp_path / "a"), *flags]) == 0
    assert main(["--out", str(tmp_path / "b"), *flags]) == 0
    a, b = (torch.load(tmp_path / r / "last.pt", weights_only=True)["model"] for r in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="not a reconstructor checkpoint"):
        load_reconstructor(tmp_path / "a" / "last.pt")


def test_init_starts_from_a_checkpoints_weights(render_dir, tmp_path) -> None:
    base = tmp_path / "base"
    train_recon(render_dir, base, TINY_MODEL, TINY_TRAINING, QUIET)
    one_step = dataclasses.replace(QUIET, max_steps=1)
    tuned = dataclasses.replace(TINY_TRAINING, init=str(base / "last.pt"),
                                lr=TINY_TRAINING.lr / 100)
    train_recon(render_dir, tmp_path / "tuned", TINY_MODEL, tuned, one_step)
    train_recon(render_dir, tmp_path / "fresh", TINY_MODEL, TINY_TRAINING, one_step)
    start, after, fresh = (load_recon_checkpoint(run / "last.pt")["model"]
                           for run in (base, tmp_path / "tuned", tmp_path / "fresh"))

    assert weight_distance(after, start) < 0.1 * weight_distance(fresh, start)
    wider = dataclasses.replace(TINY_MODEL, channels=TINY_MODEL.channels * 2)
    with pytest.raises(ValueError, match="another reconstructor model config"):
        train_recon(render_dir, tmp_path / "mismatch", wider, tuned, one_step)


def test_layer_batches_are_ordered_targets_on_the_cropped_mask(render_dir) -> None:
    """Layered examples: targets on the output grid, the first layer's hits where the crop's
    coverage is, depths ordered along each pixel's ray and a resumed stream repeating them."""
    examples = LayerExamples(64, 0.2, 32)
    stream = ReconStream(render_dir, "train", examples, 2, seed=4)
    batch = next(iter(stream))
    assert batch.images.shape == (2, 4, 64, 64) and batch.depth.shape == (2, 4, 32, 32)
    assert batch.albedo.shape == (2, 4, 3, 32, 32)
    coverage = functional.avg_pool2d(batch.images[:, 3:4], 2)[:, 0] > 0.5
    first = batch.hits[:, 0] > 0
    assert (coverage == first).float().mean() > 0.95
    both = (batch.hits[:, 1:] > 0) & (batch.hits[:, :-1] > 0)
    assert (torch.diff(batch.depth, dim=1)[both] > 0).all()
    assert (batch.hits[:, 1:] <= batch.hits[:, :-1]).all()
    again = ReconStream(render_dir, "train", examples, 2, seed=4)
    again.set_epoch(0, skip_batches=1)
    stream.set_epoch(0)
    assert torch.equal(list(stream)[1].depth, next(iter(again)).depth)


def test_a_render_shard_without_layers_is_a_one_line_error(render_dir, tmp_path) -> None:
    """Shards of schema version 1 (before the layers) are refused with what to do."""
    old = tmp_path / "render"
    old.mkdir()
    shard = sorted(render_dir.glob("*.parquet"))[0]
    table = pq.read_table(shard)
    metadata = {**table.schema.metadata, b"popout.schema.version": b"1"}
    pq.write_table(table.replace_schema_metadata(metadata), old / shard.name)
    with pytest.raises(SchemaError, match="render schema version 1 but this code reads "
                                          "version 2; re-run `datagen render`") as caught:
        ReconStream(old, "train", LayerExamples(64, 0.2, 32), 2)
    assert "\n" not in str(caught.value)


def test_max_elevation_keeps_the_cameras_near_the_horizon(render_dir) -> None:
    """`--max-elevation` indexes exactly the views whose camera lies within it."""
    shards = sorted(render_dir.glob("*.parquet"))
    table = pa.concat_tables(pq.read_table(s, columns=["split", "projection", "elevation_deg"])
                             for s in shards).to_pylist()
    train = [r["elevation_deg"] for r in table
             if r["split"] == "train" and r["projection"] == "orthographic"]
    limit = float(np.median(np.abs(train)))
    near = index_views(render_dir, "train", max_elevation=limit, need_samples=False)
    assert near.n_views == sum(abs(e) <= limit for e in train)
    assert 0 < near.n_views < index_views(render_dir, "train", need_samples=False).n_views
