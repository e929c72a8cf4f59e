"""The checkpoints under models/: present, small enough to ship, loadable by the commands that
default to them, and documented in models/README.md."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipelines.inference.predict import (
    assemble_prediction,
    inference_settings,
    load_model,
    predict_pairs,
)
from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.reconstruction.reconstruct import load_reconstructor
from pipelines.shipped_models import DEFAULT_LAPLACIAN, DEFAULT_RECON, MODELS

LIMIT_BYTES = 25 * 2**20


@pytest.mark.parametrize("path", [DEFAULT_RECON, DEFAULT_LAPLACIAN], ids=lambda p: p.name)
def test_shipped_model_is_present_small_and_documented(path):
    assert path.is_file(), f"{path} is missing; models/README.md says how to make it"
    assert path.stat().st_size <= LIMIT_BYTES
    assert f"`{path.name}`" in (MODELS / "README.md").read_text()


def test_shipped_reconstructor_loads_and_answers_an_image():
    model = load_reconstructor(DEFAULT_RECON)
    size = model.config.image_size
    with torch.no_grad():
        features = model.encode(torch.zeros(1, 4, size, size))
        logits = model.occupancy_logits(features, torch.zeros(1, 5, 3))
    assert logits.shape[-2:] == (1, 5) and torch.isfinite(logits).all()


def test_shipped_laplacian_is_calibrated_and_predicts_a_symmetric_operator():
    state = load_checkpoint(DEFAULT_LAPLACIAN)
    assert "inference" in state and json.loads(state["calibration"])
    settings = inference_settings(DEFAULT_LAPLACIAN)
    model, _ = load_model(DEFAULT_LAPLACIAN)
    points = np.random.default_rng(0).normal(size=(400, 3))
    points /= np.linalg.norm(points, axis=1).max()
    prediction = predict_pairs(model, points)
    L = assemble_prediction(len(points), prediction, settings)
    assert L.shape == (400, 400) and abs(L - L.T).max() < 1e-6
    assert np.all(prediction.inv_mass > 0)
