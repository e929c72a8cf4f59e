"""The Point Transformer encoder, the pair and mass heads, and the loss."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from datagen.geometry.pairs import knn_pairs
from pipelines.data.stream import SupervisionStream
from pipelines.inference.predict import predict_pairs
from pipelines.laplacian.losses import LossWeights, laplacian_loss
from pipelines.laplacian.network import (
    PAIR_FEATURES,
    LaplacianNet,
    ModelConfig,
    Prediction,
    pair_feature,
    unordered_pairs,
)
from pipelines.laplacian.pointtransformer import farthest_point_sampling, knn, plan_levels
from pipelines.training.presets import preset

TINY = ModelConfig(channels=(16, 16, 32), blocks=(1, 1, 1), share=4, head_widths=(32, 32),
                   dropout=0.2)


@pytest.fixture(scope="module")
def shapes(supervision_dir) -> list[np.ndarray]:
    """Points of the real fixture shapes (train split), one array per shape."""
    stream = SupervisionStream(supervision_dir, "train", batch_size=8, shuffle=False)
    batch = next(iter(stream))
    cuts = batch.offsets.tolist()
    return [batch.points[a:b].numpy() for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _trained_a_little(config: ModelConfig, points: np.ndarray) -> LaplacianNet:
    """A network whose batch-norm statistics and weights moved away from their initial values."""
    torch.manual_seed(0)
    model = LaplacianNet(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    xyz = torch.from_numpy(points)
    offsets = torch.tensor([0, len(points)])
    pairs = torch.from_numpy(knn_pairs(points, config.k_pairs))
    rows = torch.arange(len(points))
    for _ in range(3):
        prediction = model(xyz, offsets, rows, pairs)
        loss = prediction.L.square().mean() + prediction.inv_mass.mean() + prediction.W.mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval()


def _numpy_fps(points: np.ndarray, m: int) -> list[int]:
    chosen, nearest = [0], np.full(len(points), np.inf)
    for _ in range(m - 1):
        nearest = np.minimum(nearest, ((points - points[chosen[-1]]) ** 2).sum(1))
        chosen.append(int(nearest.argmax()))
    return chosen


def test_l_is_exactly_symmetric_on_mutual_knn_pairs(shapes):
    points = shapes[0]
    model = _trained_a_little(TINY, points)
    knn_idx, L, _, inv_mass, _ = predict_pairs(model, points)
    slot = {(i, int(j)): s for i in range(len(points)) for s, j in enumerate(knn_idx[i])}
    mutual = [(i, j, s, slot[(j, i)]) for (i, j), s in slot.items() if (j, i) in slot]
    assert len(mutual) > len(points)
    forward = np.array([L[i, s] for i, _, s, _ in mutual])
    backward = np.array([L[j, t] for _, j, _, t in mutual])
    assert np.array_equal(forward, backward)
    assert np.unique(forward).size > len(forward) // 4
    assert inv_mass.shape == (len(points),) and np.all(inv_mass > 0)


def test_phi_is_l_at_a_full_edge(shapes):
    points = shapes[0]
    prediction = predict_pairs(_trained_a_little(TINY, points), points)
    np.testing.assert_allclose(prediction.phi * prediction.W, prediction.L, rtol=1e-5,
                               atol=1e-7)
    assert prediction.phi.shape == prediction.L.shape and np.ptp(prediction.phi) > 0


def test_rotation_averaged_prediction_is_the_mean_of_the_turned_shapes(shapes):
    points = shapes[0]
    model = _trained_a_little(TINY, points)
    one = predict_pairs(model, points)
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
    turned = [predict_pairs(model, points @ np.linalg.matrix_power(quarter, r).T)
              for r in range(5)]
    averaged = predict_pairs(model, points, rotations=4)
    # Rounding in the turned coordinates can reorder tied neighbours: compare the rows whose
    # pairs came out the same.
    same = np.all([np.all(t.knn == one.knn, axis=1) for t in turned], axis=0)
    assert same.mean() > 0.9
    for field in ("L", "W", "phi"):
        mean = np.mean([getattr(t, field)[same] for t in turned[:4]], axis=0)
        np.testing.assert_allclose(getattr(averaged, field)[same], mean, rtol=1e-4, atol=1e-6)
    mass = np.mean([t.inv_mass for t in turned[:4]], axis=0)
    np.testing.assert_allclose(averaged.inv_mass, mass, rtol=1e-4)
    # The network is not rotation-invariant, so the mean differs from a single prediction,
    # but it is invariant to the quarter turns it averages over.
    assert np.abs(averaged.L - one.L)[same].max() > 1e-4
    again = predict_pairs(model, points @ quarter.T, rotations=4)
    np.testing.assert_allclose(again.L[same], averaged.L[same], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("kind", PAIR_FEATURES)
def test_pair_features_are_symmetric_functions(kind):
    generator = torch.Generator().manual_seed(1)
    p_i, p_j = torch.rand(50, 3, generator=generator), torch.rand(50, 3, generator=generator)
    f_i, f_j = torch.randn(50, 8, generator=generator), torch.randn(50, 8, generator=generator)
    assert torch.equal(pair_feature(kind, p_i, p_j, f_i, f_j),
                       pair_feature(kind, p_j, p_i, f_j, f_i))


def test_pair_heads_give_the_same_value_when_asked_in_either_order(shapes):
    points = shapes[1]
    model = _trained_a_little(TINY, points)
    n = len(points)
    generator = torch.Generator().manual_seed(2)
    i = torch.randint(0, n, (300,), generator=generator)
    j = (i + torch.randint(1, n, (300,), generator=generator)) % n
    xyz, offsets = torch.from_numpy(points), torch.tensor([0, n])
    with torch.no_grad():
        ij = model(xyz, offsets, i, j.unsqueeze(1)).L
        ji = model(xyz, offsets, j, i.unsqueeze(1)).L
    torch.testing.assert_close(ij, ji, rtol=1e-5, atol=1e-6)


def test_unordered_pairs_share_one_slot_for_both_orders():
    rows = torch.tensor([0, 1, 2])
    partners = torch.tensor([[1, 2], [0, 2], [0, 1]])
    low, high, slot = unordered_pairs(rows, partners, 3)
    assert torch.equal(low, torch.tensor([0, 0, 1])) and torch.equal(high, torch.tensor([1, 2, 2]))
    assert slot[0, 0] == slot[1, 0] and slot[0, 1] == slot[2, 0] and slot[1, 1] == slot[2, 1]


def test_batched_shapes_match_each_shape_alone(shapes):
    model = _trained_a_little(TINY, shapes[0])
    a, b = torch.from_numpy(shapes[0]), torch.from_numpy(shapes[2])
    with torch.no_grad():
        both = model.encoder(torch.cat([a, b]), torch.tensor([0, len(a), len(a) + len(b)]))
        alone_a = model.encoder(a, torch.tensor([0, len(a)]))
        alone_b = model.encoder(b, torch.tensor([0, len(b)]))
    torch.testing.assert_close(both, torch.cat([alone_a, alone_b]), rtol=1e-4, atol=1e-5)


def test_farthest_point_sampling_matches_a_reference_per_shape():
    rng = np.random.default_rng(3)
    a, b = rng.random((120, 3)).astype(np.float32), rng.random((80, 3)).astype(np.float32)
    points = torch.from_numpy(np.concatenate([a, b]))
    chosen = farthest_point_sampling(points, torch.tensor([0, 120, 200]), torch.tensor([30, 20]))
    assert chosen[:30].tolist() == _numpy_fps(a, 30)
    assert (chosen[30:] - 120).tolist() == _numpy_fps(b, 20)


def test_knn_matches_a_kd_tree_within_each_shape():
    rng = np.random.default_rng(4)
    a, b = rng.random((150, 3)), rng.random((90, 3))
    points = torch.from_numpy(np.concatenate([a, b]).astype(np.float32))
    offsets = torch.tensor([0, 150, 240])
    found, _ = knn(points, offsets, points, offsets, 8)
    expected = np.concatenate([cKDTree(a).query(a, 8)[1], cKDTree(b).query(b, 8)[1] + 150])
    assert np.array_equal(np.sort(found.numpy(), 1), np.sort(expected, 1))


def test_every_level_keeps_at_least_k_points_and_tiny_clouds_are_refused():
    points = torch.rand(70, 3, generator=torch.Generator().manual_seed(5))
    levels = plan_levels(points, torch.tensor([0, 70]), n_levels=4, k=16, ratio=0.25)
    assert [len(level.points) for level in levels] == [70, 17, 16, 16]
    with pytest.raises(ValueError, match="needs >= 16"):
        plan_levels(points[:10], torch.tensor([0, 10]), n_levels=2, k=16, ratio=0.25)


def test_no_alpha_ablation_has_no_edge_weight_and_no_w_term(shapes):
    points = shapes[0]
    model = LaplacianNet(dataclasses.replace(TINY, use_alpha=False)).eval()
    assert model.alpha is None
    knn_idx, L, _, _, phi = predict_pairs(model, points)
    assert L.shape == knn_idx.shape == (len(points), 32) and phi is None
    prediction = model(torch.from_numpy(points), torch.tensor([0, len(points)]),
                       torch.arange(4), torch.from_numpy(knn_idx[:4]))
    assert prediction.W is None
    terms = laplacian_loss(prediction, torch.zeros(4, 32), torch.zeros(4, 32),
                           torch.ones(len(points)), LossWeights(),
                           torch.tensor([0, len(points)]))
    assert "loss_W" not in terms
    torch.testing.assert_close(terms["loss"], terms["loss_L"] + terms["loss_M"])


def test_loss_is_eq6_with_l1_and_mse_as_an_option():
    prediction = Prediction(L=torch.tensor([[1.0, -1.0]]), W=torch.tensor([[0.5, 1.0]]),
                            inv_mass=torch.tensor([2.0, 0.0]))
    L, W, m = torch.tensor([[0.0, 0.0]]), torch.tensor([[1.0, 1.0]]), torch.tensor([1.0, 1.0])
    l1 = laplacian_loss(prediction, L, W, m, LossWeights())
    assert l1["loss"].item() == pytest.approx(1.0 + 100 * 0.25 + 1.0)
    mse = laplacian_loss(prediction, L, W, m, LossWeights(lambda_w=2, lambda_m=3, kind="mse"))
    assert mse["loss"].item() == pytest.approx(1.0 + 2 * 0.125 + 3 * 1.0)


def test_presets_build_and_the_paper_one_gives_64d_features():
    paper, _ = preset("paper")
    model = LaplacianNet(paper).eval()
    points = torch.rand(300, 3, generator=torch.Generator().manual_seed(6))
    with torch.no_grad():
        features = model.encoder(points, torch.tensor([0, 300]))
    assert features.shape == (300, 64)
    with pytest.raises(ValueError, match="unknown config"):
        preset("huge")
