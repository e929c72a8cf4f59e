"""Streaming the supervision shards into training batches.

A shard directory is indexed once (file, row group, rows of the wanted split), after checking
every shard's schema kind and version. Each epoch then fixes, from the seed alone, an order of
row groups and of rows inside them, gives every distributed rank an equal contiguous share,
mixes that share through a shuffle buffer and cuts it into batches. DataLoader workers take
batches round-robin and read only the row groups those batches touch (with a small cache), so
the sample order depends on seed, epoch, rank count and batch size, never on the worker count:
a run resumed with a different `--workers` still sees the same batches.

Point clouds of different sizes are concatenated; `offsets` marks where each one starts.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch
from torch import Tensor
from torch.utils.data import IterableDataset, get_worker_info

import schemas
from pipelines.data.augment import Augmentation, move, subset
from pipelines.data.index import index_shards
from pipelines.data.row_groups import RowGroupCache
from pipelines.data.sample import Sample, full_L_values
from pipelines.laplacian.pointtransformer import Level

PAIR_SAMPLING = ("knn", "uniform")
KNN_COLUMNS = ["sample_id", "n_points", "k", "points", "knn", "L_knn", "W_knn", "inv_mass"]
FULL_L_COLUMNS = ["L_rows", "L_cols", "L_vals"]

# Leading tags keep the seed sequences of the three random choices apart: NumPy's SeedSequence
# gives [s, e] and [s, e, 0] the same stream, so a bare [seed, epoch, rank] would repeat the
# row-order stream on rank 0.
_ORDER, _BUFFER, _BATCH = 1, 2, 3

Planner = Callable[[Tensor, Tensor], list[Level]]


class _RowGroupColumns:
    """One row group's columns as flat NumPy arrays plus list offsets, sliced per row."""

    def __init__(self, table: pa.Table) -> None:
        self.values: dict[str, np.ndarray] = {}
        self.offsets: dict[str, np.ndarray] = {}
        self.widths: dict[str, int] = {}
        for name in table.column_names:
            column = table.column(name).combine_chunks()
            if pa.types.is_list(column.type):
                child = column.values
                self.widths[name] = 1
                if pa.types.is_fixed_size_list(child.type):
                    self.widths[name] = child.type.list_size
                    child = child.flatten()
                self.offsets[name] = column.offsets.to_numpy()
                self.values[name] = child.to_numpy(zero_copy_only=False)
            else:
                self.values[name] = column.to_numpy(zero_copy_only=False)

    def list_value(self, name: str, row: int) -> np.ndarray:
        start, stop = self.offsets[name][row], self.offsets[name][row + 1]
        width = self.widths[name]
        return self.values[name][start * width : stop * width]

    def sample(self, row: int, scales: dict[str, str], full_L: bool) -> Sample:
        """The row as a Sample, labels divided by their scale columns."""
        n, k = int(self.values["n_points"][row]), int(self.values["k"][row])
        knn = self.list_value("knn", row)
        if knn.size != n * k:
            raise schemas.SchemaError(f"row {row}: knn has {knn.size} values, not n*k = {n * k}")
        L_scale = float(self.values[scales["L_knn"]][row])
        sample = Sample(
            sample_id=str(self.values["sample_id"][row]),
            points=self.list_value("points", row).reshape(n, 3),
            knn=knn.reshape(n, k),
            L=(self.list_value("L_knn", row) / L_scale).astype(np.float32).reshape(n, k),
            W=self.list_value("W_knn", row).astype(np.float32).reshape(n, k),
            inv_mass=(self.list_value("inv_mass", row)
                      / self.values[scales["inv_mass"]][row]).astype(np.float32),
        )
        if full_L:
            keys = (self.list_value("L_rows", row).astype(np.int64) * n
                    + self.list_value("L_cols", row))
            order = np.argsort(keys)
            sample.full_keys = keys[order]
            sample.full_values = (self.list_value("L_vals", row)[order] / L_scale)
        return sample


@dataclass
class Batch:
    """A concatenated batch: points [N, 3] with offsets [B + 1]; the queried pair rows [R]
    with partners, L and W [R, k] (global indices); inverse masses [N]; and optionally the
    encoder's sampling plan, computed by the data worker."""

    sample_ids: list[str]
    points: Tensor
    offsets: Tensor
    rows: Tensor
    partners: Tensor
    L: Tensor
    W: Tensor
    inv_mass: Tensor
    levels: list[Level] | None = None

    def _map(self, fn: Callable[[Tensor], Tensor]) -> Batch:
        moved: dict[str, Any] = {}
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, Tensor):
                value = fn(value)
            elif field.name == "levels" and value is not None:
                value = [Level(**{k: None if v is None else fn(v) for k, v in vars(lv).items()})
                         for lv in value]
            moved[field.name] = value
        return Batch(**moved)

    def to(self, device: torch.device | str) -> Batch:
        """The batch on `device`."""
        return self._map(lambda t: t.to(device, non_blocking=True))

    def pin_memory(self) -> Batch:
        """The batch in pinned host memory (DataLoader calls this with pin_memory=True)."""
        return self._map(lambda t: t.pin_memory())

    @property
    def n_shapes(self) -> int:
        return len(self.sample_ids)


def _uniform_pairs(sample: Sample, rows: np.ndarray, k: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The "no KPS" ablation: k partners per row drawn uniformly from the other points, with
    L looked up in the full ground-truth L (zero where the pair shares no tet edge)."""
    n = len(sample.points)
    partners = rng.integers(0, n - 1, size=(len(rows), k))
    partners += partners >= rows[:, None]
    return partners, full_L_values(sample, rows, partners)


def collate(
    samples: list[Sample],
    rng: np.random.Generator,
    pair_sampling: str = "knn",
    pair_rows: int | None = None,
    planner: Planner | None = None,
    augment: Augmentation | None = None,
) -> Batch:
    """Concatenate shapes into a Batch.

    `augment` first replaces each shape by a random point subset with recomputed KNN pairs and
    labels, rotated and scaled (see `pipelines.data.augment`). `pair_rows` then keeps the pairs
    of that many random points per shape (all when None), which bounds the cost of the pair
    heads in training; every point still gets a mass label, and the encoder sees every point.
    """
    if augment is not None:
        if augment.point_subset is not None:
            samples = [subset(s, augment.point_subset, rng, augment.density_jitter)
                       for s in samples]
        samples = [replace(s, points=move(s.points, augment, rng)) for s in samples]
    rows, partners, L, W, offset = [], [], [], [], 0
    for sample in samples:
        n, k = sample.knn.shape
        keep = np.arange(n)
        if pair_rows is not None and pair_rows < n:
            keep = np.sort(rng.choice(n, size=pair_rows, replace=False))
        if pair_sampling == "uniform":
            cols, values = _uniform_pairs(sample, keep, k, rng)
            rows_W = (values != 0).astype(np.float32)
        else:
            cols, values, rows_W = sample.knn[keep], sample.L[keep], sample.W[keep]
        rows.append(keep + offset)
        partners.append(cols.astype(np.int64) + offset)
        L.append(values)
        W.append(rows_W)
        offset += n
    sizes = [len(sample.points) for sample in samples]
    points = torch.from_numpy(np.concatenate([s.points for s in samples]).astype(np.float32))
    offsets = torch.from_numpy(np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64))
    return Batch(
        sample_ids=[s.sample_id for s in samples],
        points=points,
        offsets=offsets,
        rows=torch.from_numpy(np.concatenate(rows).astype(np.int64)),
        partners=torch.from_numpy(np.concatenate(partners)),
        L=torch.from_numpy(np.concatenate(L)),
        W=torch.from_numpy(np.concatenate(W)),
        inv_mass=torch.from_numpy(np.concatenate([s.inv_mass for s in samples])),
        levels=planner(points, offsets) if planner is not None else None,
    )


def stream_order(groups: Sequence[Any], shuffle: bool,
                 rng: np.random.Generator) -> list[tuple[int, int]]:
    """(group, row) references of `groups` (anything with `.rows`) in streaming order: the
    groups, and the rows within each, permuted by `rng` when shuffling, else in file order.
    Reading a whole row group before the next keeps Parquet reads sequential."""
    order = rng.permutation(len(groups)) if shuffle else np.arange(len(groups))
    sequence = []
    for g in order:
        rows = rng.permutation(groups[g].rows) if shuffle else groups[g].rows
        sequence += [(int(g), int(r)) for r in rows]
    return sequence


def buffer_shuffle(items: list[Any], size: int, rng: np.random.Generator) -> list[Any]:
    """The order a streaming shuffle buffer of `size` slots emits `items` in."""
    buffer, out = [], []
    for item in items:
        if len(buffer) < size:
            buffer.append(item)
            continue
        slot = int(rng.integers(size))
        out.append(buffer[slot])
        buffer[slot] = item
    return out + [buffer[i] for i in rng.permutation(len(buffer))]


class SupervisionStream(IterableDataset):
    """Batches of one split of supervision shard directories, for a DataLoader with
    `batch_size=None`.

    Parameters
    ----------
    directory
        `DATA/supervision`, or several (a mix, see `index_shards`).
    split
        "train", "val" or "test".
    batch_size
        Shapes per batch.
    seed
        Fixes row order, shuffle buffer, pair subsampling and uniform pairs.
    shuffle, shuffle_buffer
        Shuffle row groups, rows within them, and a buffer of this many rows.
    pair_sampling, pair_rows
        See `collate`.
    rank, world_size
        Distributed position. With `equal_shares` every rank gets the same number of rows
        (the few left over are dropped, different ones each epoch), as DDP needs.
    planner
        If given, workers compute the encoder's sampling plan for each batch.
    augment
        Training-time changes to every sample (see `collate`).
    """

    def __init__(
        self,
        directory: str | Path | Sequence[str | Path],
        split: str,
        batch_size: int,
        seed: int = 0,
        shuffle: bool = True,
        shuffle_buffer: int = 32,
        pair_sampling: str = "knn",
        pair_rows: int | None = None,
        rank: int = 0,
        world_size: int = 1,
        equal_shares: bool = True,
        planner: Planner | None = None,
        augment: Augmentation | None = None,
    ) -> None:
        super().__init__()
        if pair_sampling not in PAIR_SAMPLING:
            raise ValueError(f"pair_sampling must be one of {PAIR_SAMPLING}")
        if batch_size < 1:
            raise ValueError("batch_size must be at least 1")
        self.index = index_shards(directory, split)
        self.split, self.batch_size, self.seed = split, batch_size, seed
        self.shuffle, self.shuffle_buffer = shuffle, max(1, shuffle_buffer)
        self.pair_sampling, self.pair_rows = pair_sampling, pair_rows
        self.rank, self.world_size, self.equal_shares = rank, world_size, equal_shares
        self.planner, self.augment = planner, augment
        self.columns = KNN_COLUMNS + list(set(self.index.scales.values()))
        self.full_L = pair_sampling == "uniform" or (augment is not None
                                                      and augment.needs_full_L)
        if self.full_L:
            self.columns += FULL_L_COLUMNS
        self.epoch, self.skip = 0, 0
        if equal_shares and 0 < self.index.n_rows < world_size:
            raise ValueError(f"{self.index.n_rows} {split} shapes cannot feed {world_size} ranks")

    def set_epoch(self, epoch: int, skip_batches: int = 0) -> None:
        """Select the epoch to stream, starting after its first `skip_batches` batches."""
        self.epoch, self.skip = epoch, skip_batches

    def _share(self, epoch: int) -> list[tuple[int, int]]:
        """This rank's (row group, row) references for an epoch, in streaming order."""
        sequence = stream_order(self.index.groups, self.shuffle,
                                np.random.default_rng([_ORDER, self.seed, epoch]))
        if self.equal_shares:
            share = len(sequence) // self.world_size
            start, stop = self.rank * share, (self.rank + 1) * share
        else:
            bounds = np.linspace(0, len(sequence), self.world_size + 1).astype(int)
            start, stop = bounds[self.rank], bounds[self.rank + 1]
        mine = sequence[start:stop]
        if self.shuffle:
            mine = buffer_shuffle(mine, self.shuffle_buffer,
                                  np.random.default_rng([_BUFFER, self.seed, epoch, self.rank]))
        return mine

    def epoch_batches(self, epoch: int) -> list[list[tuple[int, int]]]:
        """This rank's batches of (row group, row) references for an epoch."""
        mine = self._share(epoch)
        return [mine[i : i + self.batch_size] for i in range(0, len(mine), self.batch_size)]

    def batches_per_epoch(self) -> int:
        """How many batches each rank streams per epoch (the same every epoch)."""
        return len(self.epoch_batches(0))

    def __iter__(self) -> Iterator[Batch]:
        info = get_worker_info()
        worker, workers = (0, 1) if info is None else (info.id, info.num_workers)
        batches = self.epoch_batches(self.epoch)
        rows_per_group = self.index.n_rows / max(1, len(self.index.groups))
        cache = RowGroupCache(_RowGroupColumns, self.columns,
                              capacity=int(np.ceil(self.shuffle_buffer / rows_per_group)) + 2)
        groups = self.index.groups
        for b in range(self.skip + worker, len(batches), workers):
            samples = [cache.get(groups[g].path, groups[g].index).sample(r, self.index.scales,
                                                                         self.full_L)
                       for g, r in batches[b]]
            rng = np.random.default_rng([_BATCH, self.seed, self.epoch, self.rank, b])
            yield collate(samples, rng, self.pair_sampling, self.pair_rows, self.planner,
                          self.augment)
