"""Training-time augmentation: random point subsets (of a random size and drifting density)
with labels from the full L, rotation about the up axis, scaling; checked against the shards'
own full L."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse
from scipy.spatial.distance import cdist

from pipelines.data.augment import Augmentation, move, subset
from pipelines.data.index import index_shards
from pipelines.data.sample import Sample
from pipelines.data.stream import SupervisionStream
from pipelines.evaluation.shapes import load_shape, read_labels


def shard_sample(ref) -> tuple[Sample, np.ndarray]:
    """A Sample built from the shard through the evaluation readers, and its full L."""
    shape, labels = load_shape(ref), read_labels(ref)
    upper = sparse.triu(shape.L).tocoo()
    keys = upper.row.astype(np.int64) * ref.n_points + upper.col
    order = np.argsort(keys)
    sample = Sample(ref.sample_id, shape.points.astype(np.float32), labels.knn,
                    labels.L.astype(np.float32), (labels.L != 0).astype(np.float32),
                    labels.inv_mass.astype(np.float32), keys[order], upper.data[order])
    return sample, shape.L.toarray()


def test_a_subset_has_its_own_knn_and_the_full_L_at_those_pairs(supervision_dir):
    ref = index_shards(supervision_dir, "train").refs[0]
    sample, full = shard_sample(ref)
    small = subset(sample, 300, np.random.default_rng(0))
    chosen = np.flatnonzero((cdist(small.points, sample.points) == 0).any(axis=0))
    assert len(small.points) == 300 and len(chosen) == 300
    # Neighbours: brute force over the subset's own points.
    distances = cdist(small.points.astype(np.float64), small.points.astype(np.float64))
    np.fill_diagonal(distances, np.inf)
    expected = np.sort(distances, axis=1)[:, : small.knn.shape[1]]
    np.testing.assert_allclose(np.take_along_axis(distances, small.knn, axis=1), expected,
                               rtol=1e-6)
    # Labels: the shape's full ground-truth L at those pairs.
    np.testing.assert_allclose(small.L, full[chosen[:, None], chosen[small.knn]], rtol=1e-6)
    np.testing.assert_array_equal(small.W, small.L != 0)
    assert 0 < small.W.mean() < 1
    np.testing.assert_array_equal(small.inv_mass, sample.inv_mass[chosen])
    assert subset(sample, ref.n_points + 5, np.random.default_rng(0)) is sample


def test_density_jitter_draws_fewer_points_piled_on_one_side(supervision_dir):
    ref = index_shards(supervision_dir, "train").refs[0]
    sample, full = shard_sample(ref)
    rng = np.random.default_rng(0)
    even = [subset(sample, 300, rng) for _ in range(20)]
    drifting = [subset(sample, 300, rng, density_jitter=0.5) for _ in range(20)]
    sizes = {len(s.points) for s in drifting}
    assert min(sizes) >= 150 and max(sizes) <= 300 and len(sizes) > 5

    def offset(draws: list[Sample]) -> float:
        """Mean distance of a draw's centroid from the cloud's."""
        centre = sample.points.mean(axis=0)
        return float(np.mean([np.linalg.norm(s.points.mean(axis=0) - centre) for s in draws]))

    assert offset(drifting) > 3 * offset(even)
    small = drifting[0]
    chosen = np.flatnonzero((cdist(small.points, sample.points) == 0).any(axis=0))
    np.testing.assert_allclose(small.L, full[chosen[:, None], chosen[small.knn]], rtol=1e-6)


def test_density_jitter_needs_a_subset_and_a_strength_below_one():
    with pytest.raises(ValueError, match="give a point subset size"):
        Augmentation(density_jitter=0.5)
    with pytest.raises(ValueError, match="density jitter must lie in"):
        Augmentation(point_subset=100, density_jitter=1.0)


def test_rotation_keeps_the_up_axis_and_scaling_scales_distances():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(50, 3)).astype(np.float32)
    turned = move(points, Augmentation(rotate_up=True), np.random.default_rng(2))
    np.testing.assert_allclose(turned[:, 2], points[:, 2], atol=1e-6)
    np.testing.assert_allclose(cdist(turned, turned), cdist(points, points), atol=1e-5)
    assert np.abs(turned[:, :2] - points[:, :2]).max() > 0.1
    scaled = move(points, Augmentation(scale_jitter=0.2), np.random.default_rng(3))
    ratio = cdist(scaled, scaled)[np.triu_indices(50, 1)] / cdist(points, points)[
        np.triu_indices(50, 1)]
    assert np.ptp(ratio) < 1e-5 and 0.8 <= ratio[0] <= 1.2 and abs(ratio[0] - 1) > 1e-4


def test_augmented_batches_are_fixed_by_the_seed(supervision_dir):
    def first(seed: int):
        augment = Augmentation(point_subset=300, rotate_up=True, scale_jitter=0.1)
        stream = SupervisionStream(supervision_dir, "train", batch_size=2, seed=seed,
                                   augment=augment)
        return next(iter(stream))

    a, b, c = first(4), first(4), first(5)
    np.testing.assert_array_equal(a.points.numpy(), b.points.numpy())
    np.testing.assert_array_equal(a.L.numpy(), b.L.numpy())
    assert a.offsets.tolist() == [0, 300, 600]
    assert not np.array_equal(a.points.numpy(), c.points.numpy())
