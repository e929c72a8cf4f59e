"""Fixtures of the reconstructor tests: tiny orthographic renders of the fixture meshes (with
32 x 32 depth layers) and both reconstructors trained on them for a few seconds, all on one
torch thread."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from pipelines.reconstruction.config import (
    LayeredModelConfig,
    LayeredTrainConfig,
    ReconModelConfig,
    ReconTrainConfig,
)
from pipelines.reconstruction.loop import train_recon
from pipelines.trainer.run_options import RunOptions
from tests.conftest import run_datagen
from tests.fixtures.meshes import write_good_meshes

TINY_MODEL = ReconModelConfig(image_size=64, stem_channels=16, channels=16, stacks=2, depth=2,
                              feature_dim=16, mlp_widths=(32, 16), texture_channels=8,
                              texture_feature_dim=8, texture_mlp_widths=(16,))
TINY_TRAINING = ReconTrainConfig(epochs=2, batch_size=2, lr=3e-3, query_points=256,
                                 surface_points=64, seed=3)
TINY_LAYERED = LayeredModelConfig(image_size=64, output_size=32, widths=(8, 16, 16))
TINY_LAYERED_TRAINING = LayeredTrainConfig(epochs=2, batch_size=2, lr=3e-3, chamfer_points=64,
                                           seed=3)
QUIET = RunOptions(progress=False, log_every=1)


@pytest.fixture(autouse=True)
def _one_thread(one_thread: None) -> None:
    """Every reconstructor test on one torch thread (the shared fixture)."""


@pytest.fixture(scope="session")
def recon_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """DATA of `datagen render` over the five fixture meshes: 3 orthographic 64 x 64 views
    each, balanced query points (split seed 1: box test, sphere val, the rest train)."""
    root = tmp_path_factory.mktemp("recon")
    write_good_meshes(root / "meshes")
    run_datagen("render", "--meshes", str(root / "meshes"), "--out", str(root / "data"),
                "--views", "3", "--size", "64", "--projection", "orthographic",
                "--query-points", "2000", "--surface-points", "500", "--balance-occupancy",
                "--layer-size", "32", "--seed", "1", "--split-fractions", "0.6", "0.2", "0.2",
                "--quiet")
    return root


@pytest.fixture(scope="session")
def render_dir(recon_data: Path) -> Path:
    """DATA/render: what `train recon --shards` reads."""
    return recon_data / "data" / "render"


@pytest.fixture(scope="session")
def trained(render_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """best.pt of a tiny reconstructor trained for 60 steps (enough for a surface)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("recon_run") / "run"
    train_recon(render_dir, run, TINY_MODEL, dataclasses.replace(TINY_TRAINING, epochs=12,
                                                                 batch_size=2), QUIET)
    torch.set_num_threads(before)
    return run / "last.pt"


@pytest.fixture(scope="session")
def trained_layers(render_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """last.pt of a tiny layered reconstructor trained for 30 steps."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("layers_run") / "run"
    train_recon(render_dir, run, TINY_LAYERED,
                dataclasses.replace(TINY_LAYERED_TRAINING, epochs=10), QUIET)
    torch.set_num_threads(before)
    return run / "last.pt"
