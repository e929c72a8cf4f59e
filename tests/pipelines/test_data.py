"""The streaming reader of supervision shards: contract checks, labels, order, sharding."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import scipy.sparse as sp
from torch.utils.data import DataLoader

import schemas
from pipelines.data.index import find_shards, index_shards
from pipelines.data.stream import SupervisionStream, buffer_shuffle


def _all_rows(directory: Path) -> list[dict]:
    columns = ["sample_id", "split", "n_points", "k", "L_knn", "inv_mass", "L_scale",
               "inv_mass_scale", "L_rows", "L_cols", "L_vals"]
    return [row for path in sorted(directory.glob("*.parquet"))
            for row in pq.read_table(path, columns=columns).to_pylist()]


def _ids(stream: SupervisionStream, workers: int = 0) -> list[list[str]]:
    loader = DataLoader(stream, batch_size=None, num_workers=workers)
    return [batch.sample_ids for batch in loader]


def test_reads_every_row_of_a_split_with_normalized_labels(supervision_dir):
    rows = {r["sample_id"]: r for r in _all_rows(supervision_dir) if r["split"] == "train"}
    stream = SupervisionStream(supervision_dir, "train", batch_size=3, shuffle=False)
    seen = 0
    for batch in stream:
        for b, sample_id in enumerate(batch.sample_ids):
            row = rows[sample_id]
            start, stop = int(batch.offsets[b]), int(batch.offsets[b + 1])
            assert stop - start == row["n_points"]
            inside = (batch.rows >= start) & (batch.rows < stop)
            expected = np.asarray(row["L_knn"]) / row["L_scale"]
            np.testing.assert_allclose(batch.L[inside].numpy().ravel(), expected, rtol=1e-6)
            assert batch.partners[inside].min() >= start and batch.partners[inside].max() < stop
            masses = batch.inv_mass[start:stop].numpy()
            np.testing.assert_allclose(masses, np.asarray(row["inv_mass"]) / row["inv_mass_scale"],
                                       rtol=1e-6)
            seen += 1
    assert seen == len(rows)


def test_an_empty_directory_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no supervision shards"):
        find_shards(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        SupervisionStream(tmp_path / "missing", "train", batch_size=1)


def test_a_schema_version_mismatch_is_a_clear_error(supervision_dir, tmp_path):
    source = sorted(supervision_dir.glob("*.parquet"))[0]
    table = pq.read_table(source)
    metadata = {**table.schema.metadata, schemas.VERSION_KEY: b"999"}
    pq.write_table(table.replace_schema_metadata(metadata), tmp_path / "part-00000.parquet")
    with pytest.raises(schemas.SchemaError, match="version 999.*rerun the same `datagen superv"):
        SupervisionStream(tmp_path, "train", batch_size=1)


def test_order_is_fixed_by_seed_and_epoch_and_shuffled_across_epochs(supervision_dir):
    stream = SupervisionStream(supervision_dir, "train", batch_size=1, seed=7)
    again = SupervisionStream(supervision_dir, "train", batch_size=1, seed=7)
    orders = []
    for epoch in range(4):
        stream.set_epoch(epoch)
        again.set_epoch(epoch)
        orders.append(_ids(stream))
        assert orders[-1] == _ids(again)
    assert len({json.dumps(order) for order in orders}) > 1
    assert all(sorted(order) == sorted(orders[0]) for order in orders)


def test_worker_count_does_not_change_the_batches_and_skipping_resumes_them(supervision_dir):
    stream = SupervisionStream(supervision_dir, "train", batch_size=1, seed=3)
    stream.set_epoch(2)
    whole = _ids(stream, workers=0)
    assert _ids(stream, workers=2) == whole
    stream.set_epoch(2, skip_batches=1)
    assert _ids(stream, workers=2) == _ids(stream, workers=0) == whole[1:]


def test_ranks_get_equal_disjoint_shares(supervision_dir):
    n_train = sum(r["split"] == "train" for r in _all_rows(supervision_dir))
    shares = []
    for rank in range(2):
        stream = SupervisionStream(supervision_dir, "train", batch_size=1, seed=1, rank=rank,
                                   world_size=2)
        shares.append([i for ids in _ids(stream) for i in ids])
    assert len(shares[0]) == len(shares[1]) == n_train // 2
    assert not set(shares[0]) & set(shares[1])


def test_pair_rows_subsample_keeps_rows_with_their_own_labels(supervision_dir):
    full = next(iter(SupervisionStream(supervision_dir, "train", batch_size=1, shuffle=False)))
    part = next(iter(SupervisionStream(supervision_dir, "train", batch_size=1, shuffle=False,
                                       pair_rows=50)))
    assert part.rows.shape == (50,) and len(set(part.rows.tolist())) == 50
    np.testing.assert_array_equal(part.L.numpy(), full.L[part.rows].numpy())
    np.testing.assert_array_equal(part.partners.numpy(), full.partners[part.rows].numpy())
    assert part.inv_mass.shape == full.inv_mass.shape


def test_uniform_pairs_take_their_labels_from_the_full_laplacian(supervision_dir):
    rows = {r["sample_id"]: r for r in _all_rows(supervision_dir)}
    stream = SupervisionStream(supervision_dir, "train", batch_size=1, shuffle=False,
                               pair_sampling="uniform", pair_rows=200)
    batch = next(iter(stream))
    row = rows[batch.sample_ids[0]]
    n = row["n_points"]
    upper = sp.coo_matrix((row["L_vals"], (row["L_rows"], row["L_cols"])), shape=(n, n))
    full = (upper + sp.triu(upper, 1).T).tocsr() / row["L_scale"]
    i = np.repeat(batch.rows.numpy(), batch.partners.shape[1])
    j = batch.partners.numpy().ravel()
    assert not np.any(i == j)
    np.testing.assert_allclose(batch.L.numpy().ravel(), np.asarray(full[i, j]).ravel(),
                               rtol=1e-6)
    np.testing.assert_array_equal(batch.W.numpy(), (batch.L.numpy() != 0).astype(np.float32))


def test_buffer_shuffle_is_a_permutation_and_a_one_slot_buffer_keeps_order():
    items = list(range(50))
    rng = np.random.default_rng(0)
    assert sorted(buffer_shuffle(items, 8, rng)) == items
    assert buffer_shuffle(items, 8, np.random.default_rng(1)) != items
    assert buffer_shuffle(items, 1, rng) == items


def test_a_uri_folder_streams_what_its_path_streams(supervision_dir):
    uri = supervision_dir.resolve().as_uri()  # file://...: read through pyarrow.fs
    assert all(isinstance(shard, str) and shard.startswith("file://")
               for shard in find_shards(uri))
    by_path = SupervisionStream(supervision_dir, "train", batch_size=2, seed=5)
    by_uri = SupervisionStream(uri, "train", batch_size=2, seed=5)
    for mine, theirs in zip(by_uri, by_path, strict=True):
        assert mine.sample_ids == theirs.sample_ids
        np.testing.assert_array_equal(mine.L.numpy(), theirs.L.numpy())
    with pytest.raises(ValueError, match="does not exist"):
        SupervisionStream(uri + "-missing", "train", batch_size=1)


def test_several_folders_stream_their_mix_and_must_agree_on_k(supervision_dir, tmp_path):
    """`train --shards A B` reads every row of both; folders of two KNN sizes are refused."""
    copy = tmp_path / "copy"
    shutil.copytree(supervision_dir, copy)
    one = index_shards(supervision_dir, "train")
    mix = index_shards([supervision_dir, copy], "train")
    assert mix.n_rows == 2 * one.n_rows and mix.k == one.k
    stream = SupervisionStream([supervision_dir, copy], "train", batch_size=1, shuffle=False)
    assert len(list(stream)) == 2 * one.n_rows
    other_k = tmp_path / "other-k"
    other_k.mkdir()
    shard = sorted(supervision_dir.glob("*.parquet"))[0]
    table = pq.read_table(shard)
    column = table.schema.get_field_index("k")
    field = table.schema.field(column)
    table = table.set_column(column, field, pa.array([one.k + 1] * table.num_rows, field.type))
    pq.write_table(table, other_k / shard.name)
    with pytest.raises(ValueError, match="mix KNN sizes"):
        index_shards([supervision_dir, other_k], "train")
