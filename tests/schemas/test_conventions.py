"""The shared conventions: label scales as data, L storage, splits, normalization, generators."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import schemas
from schemas.conventions import (
    UNSEEN_FAMILIES,
    assign_family_split,
    assign_split,
    full_laplacian,
    keyed_rng,
    label_scales,
    shape_family,
    to_unit_sphere,
    upper_triangle,
)


def test_label_scales_are_read_from_the_schema_metadata():
    schema = schemas.load_schema("supervision")
    metadata = schemas.schema_metadata(schema)
    assert label_scales(metadata, schema.names) == {"L_knn": "L_scale",
                                                    "inv_mass": "inv_mass_scale"}
    with pytest.raises(schemas.SchemaError, match="normalizes L_knn"):
        label_scales({}, schema.names)
    renamed = {"label_normalization": {**metadata["label_normalization"],
                                       "L_knn": {"divide_by": "no_such_column"}}}
    with pytest.raises(schemas.SchemaError, match="normalizes L_knn"):
        label_scales(renamed, schema.names)


def test_full_laplacian_inverts_upper_triangle():
    rng = np.random.default_rng(0)
    dense = sp.random(30, 30, density=0.2, random_state=1).toarray()
    L = sp.csr_matrix(dense + dense.T - np.diag(rng.random(30)))
    rows, cols, vals = upper_triangle(L)
    assert np.all(rows <= cols)
    np.testing.assert_array_equal(full_laplacian(30, rows, cols, vals).toarray(), L.toarray())
    with pytest.raises(schemas.SchemaError, match="upper triangle"):
        full_laplacian(30, cols, rows, vals)


def test_splits_are_stable_and_follow_the_fractions():
    fractions = (0.7, 0.1, 0.2)
    splits = [assign_split(f"subject-{i}", 7, fractions) for i in range(3000)]
    assert splits == [assign_split(f"subject-{i}", 7, fractions) for i in range(3000)]
    shares = [splits.count(name) / len(splits) for name in ("train", "val", "test")]
    np.testing.assert_allclose(shares, fractions, atol=0.03)
    assert splits != [assign_split(f"subject-{i}", 8, fractions) for i in range(3000)]


def test_unseen_families_are_test_whole_and_seen_ones_split_by_subject():
    fractions = (0.8, 0.1, 0.1)
    for family in UNSEEN_FAMILIES:
        assert {assign_family_split(family, f"{family}-{i:04d}", seed, fractions)
                for i in range(200) for seed in (0, 1)} == {"test"}
    seen = [assign_family_split("robots", f"robots-{i:04d}", 7, fractions) for i in range(3000)]
    assert seen == [assign_split(f"robots-{i:04d}", 7, fractions) for i in range(3000)]
    shares = [seen.count(name) / len(seen) for name in ("train", "val", "test")]
    np.testing.assert_allclose(shares, fractions, atol=0.03)


def test_unit_sphere_frame():
    points = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 3.0], [2.0, 4.0, 3.0]])
    normalized, center, scale = to_unit_sphere(points)
    np.testing.assert_allclose(center, [2.0, 3.0, 3.0])
    assert np.isclose(np.linalg.norm(normalized, axis=1).max(), 1.0)
    np.testing.assert_allclose(normalized * scale + center, points)
    with pytest.raises(ValueError, match="no extent"):
        to_unit_sphere(np.ones((4, 3)))


def test_keyed_rng_depends_on_seed_and_keys_only():
    first = keyed_rng(3, "abc", "cameras").random(4)
    np.testing.assert_array_equal(first, keyed_rng(3, "abc", "cameras").random(4))
    assert not np.array_equal(first, keyed_rng(3, "abc", "lights").random(4))
    assert not np.array_equal(first, keyed_rng(4, "abc", "cameras").random(4))


def test_shape_family_is_read_only_from_a_family_split_key():
    assert shape_family("quadrupeds/quadrupeds-0003", "quadrupeds-0003") == "quadrupeds"
    assert shape_family("subject-0001", "subject-0001") is None
    assert shape_family("bodies/subject-0001/pose-00.ply", "subject-0001") is None
    assert shape_family("a/b", None) is None
