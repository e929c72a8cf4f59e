"""The encoder's geometry: the CPU searches (KD-tree, fpsample) against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipelines.laplacian import pointtransformer as pt
from pipelines.laplacian.network import LaplacianNet, ModelConfig


def _clouds(seed: int, sizes: list[int], duplicates: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random float32 clouds in the unit cube, concatenated; each repeats `duplicates` points."""
    rng = np.random.default_rng(seed)
    parts = []
    for n in sizes:
        cloud = rng.random((n, 3)).astype(np.float32)
        cloud[n - duplicates :] = cloud[rng.choice(n - duplicates, duplicates)]
        parts.append(cloud[rng.permutation(n)])
    offsets = torch.tensor(np.concatenate([[0], np.cumsum(sizes)]))
    return torch.from_numpy(np.concatenate(parts)), offsets


def _brute_knn(query: np.ndarray, ref: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Local indices and distances of the k nearest refs from a full float64 distance matrix."""
    d = np.linalg.norm(query[:, None].astype(np.float64) - ref[None].astype(np.float64), axis=-1)
    order = np.argsort(d, axis=1, kind="stable")[:, :k]
    return order, np.take_along_axis(d, order, 1)


def _check_against_brute(query, q_offsets, ref, r_offsets, k, exact_sets: bool) -> None:
    found, dist = pt.knn(query, q_offsets, ref, r_offsets, k)
    assert found.shape == dist.shape == (len(query), k) and found.dtype == torch.long
    for b in range(len(q_offsets) - 1):
        q0, q1, r0, r1 = (int(q_offsets[b]), int(q_offsets[b + 1]),
                          int(r_offsets[b]), int(r_offsets[b + 1]))
        want_idx, want_dist = _brute_knn(query[q0:q1].numpy(), ref[r0:r1].numpy(), k)
        got = found[q0:q1].numpy()
        assert ((got >= r0) & (got < r1)).all()
        # The same distances, nearest first: any set differences are between tied points.
        np.testing.assert_allclose(dist[q0:q1].numpy(), want_dist, rtol=1e-5, atol=1e-6)
        if exact_sets:
            assert np.array_equal(np.sort(got, 1) - r0, np.sort(want_idx, 1))


@pytest.fixture(params=["kd_tree", "blocks"])
def search(request, monkeypatch) -> str:
    """Run a test with the CPU KD-tree search and with the device (block) search on CPU."""
    if request.param == "blocks":
        monkeypatch.setattr(pt, "_kd_tree_search", pt._block_search)
        monkeypatch.setattr(pt, "_KNN_BLOCK_ELEMENTS", 1000)  # several blocks per shape
    return request.param


@pytest.mark.parametrize("k", [1, 8, 16])
def test_knn_matches_brute_force_within_each_shape(search, k):
    points, offsets = _clouds(0, [150, 90, 40])
    _check_against_brute(points, offsets, points, offsets, k, exact_sets=True)
    found, dist = pt.knn(points, offsets, points, offsets, k)
    assert torch.equal(found[:, 0], torch.arange(len(points))) and not dist[:, 0].any()


def test_knn_between_levels_matches_brute_force(search):
    fine, fine_offsets = _clouds(1, [200, 120])
    coarse, coarse_offsets = _clouds(2, [50, 30])
    _check_against_brute(fine, fine_offsets, coarse, coarse_offsets, 3, exact_sets=True)
    _check_against_brute(coarse, coarse_offsets, fine, fine_offsets, 16, exact_sets=True)


def test_knn_with_duplicate_points_and_k_equal_to_n(search):
    points, offsets = _clouds(3, [60, 45], duplicates=15)
    _check_against_brute(points, offsets, points, offsets, 8, exact_sets=False)
    found, dist = pt.knn(points, offsets, points, offsets, 45)
    assert not dist[:, 0].any()  # itself or a duplicate of itself first
    assert (np.sort(found[60:].numpy(), 1) == np.arange(60, 105)).all()
    with pytest.raises(ValueError, match="fewer than k=46"):
        pt.knn(points, offsets, points, offsets, 46)


def test_kd_tree_and_block_search_agree_on_a_larger_cloud():
    points = torch.rand(3000, 3, generator=torch.Generator().manual_seed(4))
    found = pt._kd_tree_search(points, points, 16)
    blocks = pt._block_search(points, points, 16)
    assert torch.equal(found.sort(1).values, blocks.sort(1).values)


def _numpy_fps(points: np.ndarray, m: int) -> list[int]:
    chosen, nearest = [0], np.full(len(points), np.inf, dtype=np.float32)
    for _ in range(m - 1):
        nearest = np.minimum(nearest, ((points - points[chosen[-1]]) ** 2).sum(1))
        chosen.append(int(nearest.argmax()))
    return chosen


@pytest.mark.parametrize("sample", [pt._fps_native, pt._fps_loop])
def test_farthest_point_sampling_matches_a_reference_per_shape(sample):
    points, offsets = _clouds(5, [300, 80, 17])
    counts = torch.tensor([75, 20, 16])
    chosen = sample(points, offsets, counts)
    starts = offsets[:-1].tolist()
    for b, (start, m) in enumerate(zip(starts, counts.tolist(), strict=True)):
        got = chosen[int(counts[:b].sum()) : int(counts[: b + 1].sum())] - start
        assert got.tolist() == _numpy_fps(points[start : int(offsets[b + 1])].numpy(), m)


def test_native_and_loop_sampling_agree_on_a_larger_cloud():
    points = torch.rand(5000, 3, generator=torch.Generator().manual_seed(6))
    offsets, counts = torch.tensor([0, 3000, 5000]), torch.tensor([750, 500])
    native, loop = pt._fps_native(points, offsets, counts), pt._fps_loop(points, offsets, counts)
    assert torch.equal(native, loop)


def test_encoder_output_is_unchanged_by_the_cpu_searches(monkeypatch):
    config = ModelConfig(channels=(16, 16, 32, 64), blocks=(1, 1, 1, 1), share=4)
    points, offsets = _clouds(7, [700, 400])
    torch.manual_seed(0)
    encoder = LaplacianNet(config).encoder.eval()
    with torch.no_grad():
        fast = encoder(points, offsets)
        monkeypatch.setattr(pt, "_kd_tree_search", pt._block_search)
        monkeypatch.setattr(pt, "_fps_native", pt._fps_loop)
        brute = encoder(points, offsets)
    torch.testing.assert_close(fast, brute, rtol=1e-5, atol=1e-6)
