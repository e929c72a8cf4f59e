"""The training objective, and what the log mass head can fit that the paper's cannot."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from datagen.geometry import knn_pairs
from pipelines.laplacian.losses import (
    LossWeights,
    action_error,
    centred_log_error,
    laplacian_loss,
    row_scaled,
)
from pipelines.laplacian.network import LaplacianNet, ModelConfig, Prediction

SMALL = ModelConfig(channels=(16, 32), blocks=(1, 1), k_encoder=8, share=4, head_widths=(32, 32),
                    dropout=0.0, k_pairs=8)


def test_centred_log_error_ignores_a_constant_per_shape() -> None:
    target = torch.tensor([0.01, 1.0, 100.0, 2.0, 4.0])
    offsets = torch.tensor([0, 3, 5])
    shifted = torch.log(target) + torch.tensor([5.0, 5.0, 5.0, -2.0, -2.0])
    assert centred_log_error(shifted, target, offsets) == pytest.approx(0.0, abs=1e-6)
    wrong = torch.log(target) + torch.tensor([0.0, 1.0, 0.0, 0.0, 0.0])
    assert centred_log_error(wrong, target, offsets) > 0.1


def _fit(config: ModelConfig, points: np.ndarray, target: np.ndarray, steps: int) -> np.ndarray:
    """Train only on the mass term for `steps` Adam steps; the predicted M^-1 afterwards."""
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny tensors: threads only contend
    try:
        return _train_mass(LaplacianNet(config), points, target, steps)
    finally:
        torch.set_num_threads(threads)


def _train_mass(model: LaplacianNet, points: np.ndarray, target: np.ndarray,
                steps: int) -> np.ndarray:
    config = model.config
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    xyz, goal = torch.from_numpy(points), torch.from_numpy(target)
    offsets = torch.tensor([0, len(points)])
    rows = torch.arange(len(points))
    partners = torch.from_numpy(knn_pairs(points, config.k_pairs))
    no_pairs = torch.zeros(len(points), config.k_pairs)
    weights = LossWeights(lambda_w=0.0, lambda_m=1.0)
    for _ in range(steps):
        prediction = model(xyz, offsets, rows, partners)
        loss = laplacian_loss(prediction, prediction.L.detach() + no_pairs, no_pairs, goal,
                              weights, offsets)["loss_M"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return model.eval()(xyz, offsets, rows, partners).inv_mass.numpy()


def test_log_mass_head_recovers_a_heavy_tailed_target() -> None:
    # M^-1 spanning five orders of magnitude (like fTetWild's masses), smooth in space, with
    # its mean normalized to 1 as the shards store it.
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, size=(200, 3)).astype(np.float32)
    target = np.exp(5.5 * points[:, 0]).astype(np.float32)
    target /= target.mean()
    assert target.max() / target.min() > 1e4

    def log_error(predicted: np.ndarray) -> float:
        # The relative error that matters for BBW: log ratios, up to one shape-wide constant.
        ratio = np.log(predicted) - np.log(target)
        return float(np.abs(ratio - np.median(ratio)).mean())

    log_head = _fit(SMALL, points, target, steps=100)
    sigmoid_head = _fit(dataclasses.replace(SMALL, mass_head="sigmoid"), points, target, 100)
    # Measured: log head 0.12 (off by a factor of 1.12 on average), the paper's sigmoid head
    # 0.96 (a factor of 2.6), in about 5 s on one thread.
    assert log_error(log_head) < 0.3
    assert log_error(sigmoid_head) > 3 * log_error(log_head)


def test_action_error_sees_what_entrywise_errors_hide() -> None:
    # A point with four neighbours on the axes. An error on one pair moves the row's linear
    # action; the same error on two opposite pairs cancels on every linear probe, and only the
    # quadratic probes see it.
    points = torch.tensor([[0.0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    rows, partners = torch.tensor([0]), torch.tensor([[1, 2, 3, 4]])
    L = torch.ones(1, 4)
    assert action_error(L, L, points, rows, partners) == 0
    one_pair = L + torch.tensor([[0.5, 0.0, 0.0, 0.0]])
    balanced = L + torch.tensor([[0.5, 0.5, 0.0, 0.0]])
    assert action_error(one_pair, L, points, rows, partners) > 0
    # x^2 sees 0.5 * 1 + 0.5 * 1 = 1, every other probe 0: the mean over the 9 probes is 1/9.
    assert action_error(balanced, L, points, rows, partners).item() == pytest.approx(1.0 / 9)


def test_action_term_enters_the_total_only_when_weighted() -> None:
    points = torch.rand(6, 3, generator=torch.Generator().manual_seed(0))
    rows, partners = torch.arange(6), torch.tensor([[(i + 1) % 6, (i + 2) % 6] for i in range(6)])
    prediction = Prediction(L=torch.ones(6, 2), W=None, inv_mass=torch.ones(6))
    target = torch.zeros(6, 2)
    off = laplacian_loss(prediction, target, target, torch.ones(6), LossWeights())
    on = laplacian_loss(prediction, target, target, torch.ones(6),
                        LossWeights(lambda_action=2.0), pairs=(points, rows, partners))
    assert "loss_action" not in off and on["loss_action"] > 0
    torch.testing.assert_close(on["loss"], off["loss"] + 2.0 * on["loss_action"])
    with pytest.raises(ValueError, match="points, rows and partners"):
        laplacian_loss(prediction, target, target, torch.ones(6), LossWeights(lambda_action=1.0))


def test_row_relative_weighs_fine_and_coarse_rows_alike() -> None:
    # Two rows, the second ten times finer (its L ten times smaller), each off by 10%: the
    # absolute error is led by the coarse row, the row-scaled error sees both equally.
    L = torch.tensor([[1.0, 1.0], [0.1, 0.1]])
    L_pred = L * 1.1
    absolute = LossWeights()
    relative = LossWeights(row_relative=True)
    prediction = Prediction(L=L_pred, W=None, inv_mass=torch.ones(2))
    terms = {weights.row_relative: laplacian_loss(prediction, L, L, torch.ones(2), weights)
             for weights in (absolute, relative)}
    assert terms[False]["loss_L"].item() == pytest.approx(0.055)
    scaled_pred, scaled = row_scaled(L_pred, L)
    row_errors = (scaled_pred - scaled).abs().mean(dim=1)
    torch.testing.assert_close(row_errors[0], row_errors[1])
    torch.testing.assert_close(terms[True]["loss_L"], row_errors.mean())
    # Rows of one scale: the same loss either way; a row of non-edges stays finite.
    same = torch.tensor([[1.0, -1.0], [0.5, 1.5]])
    torch.testing.assert_close(
        laplacian_loss(Prediction(same * 1.1, None, torch.ones(2)), same, same, torch.ones(2),
                       relative)["loss_L"],
        laplacian_loss(Prediction(same * 1.1, None, torch.ones(2)), same, same, torch.ones(2),
                       absolute)["loss_L"])
    empty = torch.tensor([[1.0, 1.0], [0.0, 0.0]])
    assert torch.isfinite(row_scaled(empty + 0.01, empty)[0]).all()
