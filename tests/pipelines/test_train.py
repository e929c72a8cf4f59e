"""Training: overfitting one real shape, exact resumption, checkpoints and clear errors."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import torch
from matplotlib.image import imread

from pipelines.inference.predict import load_model, predict_pairs
from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.laplacian.network import ModelConfig
from pipelines.trainer.curves import read_curve, smooth
from pipelines.trainer.run_options import RunOptions
from pipelines.training.cli import build_parser, main, resolve_configs
from pipelines.training.config import TrainConfig
from pipelines.training.loop import train
from pipelines.training.presets import preset
from tests.fixtures.state_dicts import weight_distance

REPO = Path(__file__).resolve().parents[2]
TINY = ModelConfig(channels=(16, 16, 32), blocks=(1, 1, 1), share=4, head_widths=(32, 32),
                   dropout=0.2)
SHORT = TrainConfig(epochs=2, batch_size=2, lr=2e-3, pair_rows=64, seed=5)
QUIET = RunOptions(progress=False, log_every=1)


def _train_losses(run: Path) -> list[float]:
    with open(run / "metrics.csv", newline="") as handle:
        return [float(r["loss"]) for r in csv.DictReader(handle) if r["phase"] == "train"]


@pytest.fixture(scope="module")
def one_shape(supervision_dir, tmp_path_factory) -> Path:
    """A shard folder holding only the smallest train shape of the fixture data."""
    table = pq.read_table(sorted(supervision_dir.glob("*.parquet")))
    train_rows = table.filter(pc.equal(table["split"], "train"))
    smallest = int(np.argmin(train_rows["n_points"].to_numpy()))
    folder = tmp_path_factory.mktemp("one_shape") / "supervision"
    folder.mkdir()
    pq.write_table(train_rows.slice(smallest, 1), folder / "part-00000.parquet")
    return folder


@pytest.mark.usefixtures("one_thread")
def test_training_loss_falls_tenfold_when_overfitting_one_shape(one_shape, tmp_path):
    model, fit = preset("small")
    model = dataclasses.replace(model, dropout=0.0)
    fit = dataclasses.replace(fit, epochs=150, batch_size=1, lr=1e-2)
    train(one_shape, tmp_path / "run", model, fit, QUIET)
    losses = _train_losses(tmp_path / "run")
    assert len(losses) == 150
    assert losses[0] / np.mean(losses[-10:]) >= 10


def test_resumed_run_ends_with_the_same_parameters_as_an_uninterrupted_one(supervision_dir,
                                                                           tmp_path):
    whole, pieces = tmp_path / "whole", tmp_path / "pieces"
    train(supervision_dir, whole, TINY, SHORT, QUIET)
    first = train(supervision_dir, pieces, TINY, SHORT, dataclasses.replace(QUIET, max_steps=1))
    assert first.stopped_early and first.progress.global_step == 1
    resume = dataclasses.replace(QUIET, resume=True)
    train(supervision_dir, pieces, TINY, SHORT, dataclasses.replace(resume, max_steps=3))
    train(supervision_dir, pieces, TINY, SHORT, resume)
    a, b = load_checkpoint(whole / "last.pt"), load_checkpoint(pieces / "last.pt")
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][name], b["model"][name]) for name in a["model"])
    moments_a = [s["exp_avg"] for s in a["optimizer"]["state"].values()]
    moments_b = [s["exp_avg"] for s in b["optimizer"]["state"].values()]
    assert all(torch.equal(x, y) for x, y in zip(moments_a, moments_b, strict=True))
    assert a["progress"] == b["progress"]
    assert _train_losses(whole) == _train_losses(pieces)


def test_sigint_stops_between_steps_with_a_checkpoint_to_resume(supervision_dir, tmp_path):
    run, done = tmp_path / "run", threading.Event()

    def interrupt_after_first_step() -> None:
        while not done.is_set():
            if (run / "metrics.csv").exists() and len(_train_losses(run)) >= 1:
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.01)

    watcher = threading.Thread(target=interrupt_after_first_step)
    watcher.start()
    long = dataclasses.replace(SHORT, epochs=20)
    try:
        summary = train(supervision_dir, run, TINY, long, QUIET)
    finally:
        done.set()
        watcher.join()
    assert summary.stopped_early
    stopped = load_checkpoint(run / "last.pt")["progress"]["global_step"]
    assert 1 <= stopped < long.epochs * 2
    resumed = train(supervision_dir, run, TINY, long,
                    dataclasses.replace(QUIET, resume=True, max_steps=stopped + 1))
    assert resumed.progress.global_step == stopped + 1


def test_init_starts_a_new_run_from_a_checkpoints_weights(supervision_dir, tmp_path):
    base = tmp_path / "base"
    train(supervision_dir, base, TINY, SHORT, QUIET)
    one_step = dataclasses.replace(QUIET, max_steps=1)
    tuned = dataclasses.replace(SHORT, init=str(base / "last.pt"), lr=SHORT.lr / 100)
    train(supervision_dir, tmp_path / "tuned", TINY, tuned, one_step)
    train(supervision_dir, tmp_path / "fresh", TINY, SHORT, one_step)
    start, after, fresh = (load_checkpoint(run / "last.pt")["model"]
                           for run in (base, tmp_path / "tuned", tmp_path / "fresh"))

    assert weight_distance(after, start) < 0.1 * weight_distance(fresh, start)
    assert load_checkpoint(tmp_path / "tuned" / "last.pt")["progress"]["global_step"] == 1
    wider = dataclasses.replace(TINY, channels=(32, 32, 64))
    with pytest.raises(ValueError, match="another model config .*channels"):
        train(supervision_dir, tmp_path / "mismatch", wider, tuned, one_step)


def test_checkpoints_load_weights_only_and_predict(supervision_dir, tmp_path):
    run = tmp_path / "run"
    train(supervision_dir, run, TINY, dataclasses.replace(SHORT, epochs=1), QUIET)
    for name in ("last.pt", "best.pt"):
        state = torch.load(run / name, map_location="cpu", weights_only=True)
        assert json.loads(state["model_config"])["channels"] == list(TINY.channels)
    model, config = load_model(run / "best.pt", "cpu")
    assert config == TINY and not model.training
    points = np.random.default_rng(0).random((200, 3)).astype(np.float32) - 0.5
    knn, L, _, inv_mass, _ = predict_pairs(model, points)
    assert knn.shape == L.shape == (200, 32) and inv_mass.shape == (200,)
    assert np.isfinite(L).all() and (inv_mass > 0).all()


def test_moving_average_resumes_exactly_and_loads_for_inference(supervision_dir, tmp_path):
    averaged = dataclasses.replace(SHORT, ema_decay=0.9)
    whole, pieces = tmp_path / "whole", tmp_path / "pieces"
    train(supervision_dir, whole, TINY, averaged, QUIET)
    train(supervision_dir, pieces, TINY, averaged, dataclasses.replace(QUIET, max_steps=1))
    train(supervision_dir, pieces, TINY, averaged, dataclasses.replace(QUIET, resume=True))
    a, b = load_checkpoint(whole / "ema.pt")["model"], load_checkpoint(pieces / "ema.pt")["model"]
    assert all(torch.equal(a[name], b[name]) for name in a)
    last = load_checkpoint(whole / "last.pt")["model"]
    assert a.keys() == last.keys() and weight_distance(a, last) > 0
    model, config = load_model(whole / "ema.pt", "cpu")
    assert config == TINY
    points = np.random.default_rng(0).random((200, 3)).astype(np.float32) - 0.5
    assert np.isfinite(predict_pairs(model, points)[1]).all()


def test_moving_average_without_memory_is_the_last_weights(supervision_dir, tmp_path):
    train(supervision_dir, tmp_path, TINY, dataclasses.replace(SHORT, ema_decay=1e-12), QUIET)
    average = load_checkpoint(tmp_path / "ema.pt")["model"]
    last = load_checkpoint(tmp_path / "last.pt")["model"]
    assert all(torch.allclose(average[n].float(), last[n].float(), atol=1e-6) for n in last)


def test_checkpoint_of_another_model_config_is_a_clear_error(supervision_dir, tmp_path):
    run = tmp_path / "run"
    train(supervision_dir, run, TINY, SHORT, dataclasses.replace(QUIET, max_steps=1))
    wider = dataclasses.replace(TINY, channels=(32, 32, 64))
    with pytest.raises(ValueError, match="another model config .*channels"):
        train(supervision_dir, run, wider, SHORT, dataclasses.replace(QUIET, resume=True))
    with pytest.raises(ValueError, match="already holds a checkpoint"):
        train(supervision_dir, run, TINY, SHORT, QUIET)
    state = torch.load(run / "last.pt", weights_only=True)
    state["model_config"] = wider.to_json()
    torch.save(state, tmp_path / "mismatched.pt")
    with pytest.raises(ValueError, match="do not fit"):
        load_model(tmp_path / "mismatched.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable"):
        load_model(tmp_path / "junk.pt")


def test_cli_reports_user_errors_in_one_line(tmp_path, capsys, supervision_dir):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["--shards", str(empty), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    message = capsys.readouterr().err.strip()
    assert message.count("\n") == 0 and "no supervision shards" in message
    assert main(["--shards", str(supervision_dir), "--out", str(tmp_path / "run"), "--resume",
                 "--no-progress"]) == 2
    assert "no Laplacian-network checkpoint at" in capsys.readouterr().err


def test_cli_flags_override_only_the_fields_they_name():
    args = build_parser().parse_args(["--shards", "S", "--out", "O", "--config", "small",
                                      "--channels", "8,8", "--no-alpha", "--pair-rows", "0",
                                      "--no-kps", "--lr", "0.5", "--no-progress"])
    model, fit = resolve_configs(args)
    small_model, small_fit = preset("small")
    assert model == dataclasses.replace(small_model, channels=(8, 8), blocks=(1, 1),
                                        use_alpha=False)
    assert fit == dataclasses.replace(small_fit, pair_rows=None, pair_sampling="uniform", lr=0.5)
    assert args.no_progress and not args.no_plan_in_workers and args.log_every == 10


def test_cli_trains_and_resumes_with_the_runs_own_config(supervision_dir, tmp_path, capsys):
    run = tmp_path / "run"
    args = ["--shards", str(supervision_dir), "--out", str(run), "--no-progress"]
    small = ["--config", "small", "--channels", "16,16,32", "--head-widths", "32,32",
             "--epochs", "1", "--batch-size", "2", "--pair-rows", "64", "--no-kps"]
    assert main(args + small + ["--max-steps", "1"]) == 0
    assert main(args + ["--resume"]) == 0
    state = load_checkpoint(run / "last.pt")
    assert json.loads(state["train_config"])["pair_sampling"] == "uniform"
    assert state["progress"]["epoch"] == 1
    assert "checkpoints in" in capsys.readouterr().out


def test_train_curve_plots_a_runs_train_and_validation_rows(supervision_dir, tmp_path, capsys):
    run = tmp_path / "run"
    train(supervision_dir, run, TINY, SHORT, QUIET)
    curves = read_curve(run, "loss")
    assert len(curves["train"][0]) == len(_train_losses(run)) and len(curves["val"][0]) == 2
    assert main(["curve", str(run), "--out", str(tmp_path / "c.png"),
                 "--metrics", "loss", "edge_acc"]) == 0
    picture = imread(tmp_path / "c.png")
    assert picture.shape[1] > 1.8 * picture.shape[0]  # two panels side by side
    assert (picture[..., :3].std(axis=2) > 0.1).mean() > 0.001  # coloured curves drawn
    np.testing.assert_allclose(smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1, 2, 4, 6])
    assert main(["curve", str(tmp_path), "--out", str(tmp_path / "d.png")]) == 2
    assert main(["curve", str(run), "--out", str(tmp_path / "d.png"), "--metrics", "nope"]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert "has no metrics.csv" in errors[0] and "has no column 'nope'" in errors[1]


@pytest.mark.slow
def test_two_ranks_under_torchrun_train_together(supervision_dir, tmp_path):
    run = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
               "--master_port", "29517", "-m", "pipelines.training.cli",
               "--shards", str(supervision_dir), "--out", str(run), "--config", "small",
               "--channels", "16,16,32", "--head-widths", "32,32", "--epochs", "2",
               "--batch-size", "1", "--pair-rows", "64", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=170, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    state = load_checkpoint(run / "last.pt")
    assert state["progress"]["world_size"] == 2 and len(state["rng"]) == 2
