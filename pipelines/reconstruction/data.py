"""Streaming `datagen render` shards into reconstructor batches.

One training example is one rendered view: its image and mask cropped to the object
(`pipelines.reconstruction.crop`), and points drawn from its mesh's `recon_samples` row (the
labelled query points and the coloured surface points), all in the view's normalized crop
frame. Views are indexed once (split, projection); each epoch fixes from the seed an order of
row groups, of views inside them and of a shuffle buffer, and every batch draws its points from
its own generator `[seed, epoch, batch]`, so the batches never depend on the worker count and a
resumed run sees the same ones.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyarrow as pa
import torch
from torch import Tensor
from torch.utils.data import IterableDataset, get_worker_info

import schemas
from datagen.geometry.cameras import Camera
from pipelines.data.index import RowGroup, find_shards, open_shard
from pipelines.data.row_groups import RowGroupCache
from pipelines.data.stream import buffer_shuffle, stream_order
from pipelines.reconstruction.crop import (
    CropBox,
    crop_box,
    crop_camera,
    crop_image,
    jitter_box,
    object_mask,
    to_ndc,
)
from pipelines.reconstruction.images import decode_png
from schemas.conventions import check_split

RENDER, SAMPLES = "render", "recon_samples"
INDEX_COLUMNS = ["sample_id", "source_sha256", "split", "projection", "elevation_deg"]
VIEW_COLUMNS = ["sample_id", "source_sha256", "image_png", "mask_png", "projection", "width",
                "height", "K", "world_to_camera", "near", "far", "azimuth_deg",
                "elevation_deg", "distance", "fill", "target", "fov_deg", "ortho_half_height"]
SAMPLE_COLUMNS = ["source_sha256", "radius", "query_points", "occupancy", "surface_points",
                  "surface_rgb"]
# Tags keep the seed sequences of the random choices apart (see pipelines.data.stream).
_ORDER, _BUFFER, _BATCH = 11, 12, 13


def camera_from_row(row: dict[str, Any]) -> Camera:
    """The Camera a render row was taken with."""
    return Camera(row["projection"], int(row["width"]), int(row["height"]),
                  np.asarray(row["K"], dtype=np.float64).reshape(3, 3),
                  np.asarray(row["world_to_camera"], dtype=np.float64).reshape(4, 4),
                  row["near"], row["far"], row["azimuth_deg"], row["elevation_deg"],
                  row["distance"], row["fill"], np.asarray(row["target"], dtype=np.float64),
                  row["fov_deg"], row["ortho_half_height"])


def network_input(premultiplied: np.ndarray, coverage: np.ndarray, box: CropBox,
                  size: int) -> np.ndarray:
    """The network's input (4, size, size) float32: RGB premultiplied by coverage (the object
    over black, as renders are) and the coverage, both in [0, 1], cropped to `box`."""
    stacked = np.dstack([np.asarray(premultiplied, dtype=np.float32) / 255.0,
                         np.asarray(coverage, dtype=np.float32)])
    return np.ascontiguousarray(crop_image(stacked, box, size).transpose(2, 0, 1))


def view_input(row: dict[str, Any], size: int, margin: float, jitter: float = 0.0,
               rng: np.random.Generator | None = None) -> tuple[np.ndarray, Camera, Camera]:
    """A render row's network input, its camera and the camera of its crop; with `jitter`, the
    crop box is scaled and shifted at random by `rng` (see `jitter_box`)."""
    coverage_png = decode_png(row["mask_png"])
    coverage, mask = coverage_png.astype(np.float32) / 255.0, object_mask(coverage_png)
    if not mask.any():
        raise ValueError(f"render view {row['sample_id']} shows no object (empty mask)")
    box = crop_box(mask, margin)
    if jitter > 0:
        if rng is None:
            raise ValueError("a jittered crop needs a random generator")
        box = jitter_box(box, jitter, rng)
    camera = camera_from_row(row)
    return (network_input(decode_png(row["image_png"]), coverage, box, size), camera,
            crop_camera(camera, box, size))


@dataclass(frozen=True)
class ReconIndex:
    """The views of one split and where each mesh's samples row lives."""

    groups: tuple[RowGroup, ...]
    samples: dict[str, tuple[str | Path, int, int]]

    @property
    def n_views(self) -> int:
        return sum(len(g.rows) for g in self.groups)


def _sample_rows(samples_dirs: list[Path]) -> dict[str, tuple[str | Path, int, int]]:
    """Where each mesh's `recon_samples` row lives, by its source hash."""
    samples: dict[str, tuple[str | Path, int, int]] = {}
    for samples_dir in samples_dirs:
        for path in find_shards(samples_dir, SAMPLES, "datagen render"):
            file = open_shard(path)
            schemas.check_version(file.schema_arrow, SAMPLES, where=str(path))
            for group in range(file.num_row_groups):
                shas = file.read_row_group(group, columns=["source_sha256"]).column(0)
                samples.update({sha: (path, group, row)
                                for row, sha in enumerate(shas.to_pylist())})
    return samples


def index_views(render_dirs: Path | Sequence[Path], split: str, views: str = "orthographic",
                samples_dir: Path | None = None, need_samples: bool = True,
                max_elevation: float = 90.0) -> ReconIndex:
    """Check every shard's contract and list the views of `split` (orthographic ones only
    unless `views` is "all", and only cameras within `max_elevation` degrees of the horizon)
    of one or more `DATA/render` folders; with `need_samples`, only views whose mesh has a
    samples row (samples default to each sibling `recon_samples`)."""
    check_split(split)
    dirs = [Path(render_dirs)] if isinstance(render_dirs, str | Path) else list(render_dirs)
    shards = [shard for d in dirs for shard in find_shards(d, RENDER, "datagen render")]
    samples = {}
    if need_samples:
        samples = _sample_rows([samples_dir] if samples_dir else
                               [Path(d).parent / SAMPLES for d in dirs])
    groups = []
    for path in shards:
        file = open_shard(path)
        schemas.check_version(file.schema_arrow, RENDER, where=str(path))
        for group in range(file.num_row_groups):
            table = file.read_row_group(group, columns=INDEX_COLUMNS).to_pylist()
            rows = tuple(i for i, r in enumerate(table) if r["split"] == split
                         and (views == "all" or r["projection"] == views)
                         and abs(r["elevation_deg"]) <= max_elevation
                         and (not need_samples or r["source_sha256"] in samples))
            if rows:
                groups.append(RowGroup(path, group, rows))
    return ReconIndex(tuple(groups), samples)


class TensorFields:
    """Moving a dataclass batch's tensor fields (other fields stay as they are)."""

    def _map(self, fn: Callable[[Tensor], Tensor]) -> Any:
        return type(self)(**{f.name: fn(v) if isinstance(v := getattr(self, f.name), Tensor)
                             else v for f in fields(self)})  # type: ignore[arg-type]

    def to(self, device: torch.device | str) -> Any:
        """The batch on `device`."""
        return self._map(lambda t: t.to(device, non_blocking=True))

    def pin_memory(self) -> Any:
        """The batch in pinned host memory (DataLoader calls this with pin_memory=True)."""
        return self._map(lambda t: t.pin_memory())


@dataclass
class ReconBatch(TensorFields):
    """Views (B) with their inputs (B, 4, S, S), query points (B, N, 3) in each view's
    normalized frame with occupancy (B, N), and texture points (B, M, 3) with RGB (B, M, 3)."""

    sample_ids: list[str]
    images: Tensor
    points: Tensor
    occupancy: Tensor
    surface: Tensor
    colours: Tensor


class _Rows:
    """A table's rows as dicts, list columns as NumPy arrays ([n] or [n, width]) sliced from
    one flat buffer instead of Python lists."""

    def __init__(self, table: pa.Table) -> None:
        self.n = table.num_rows
        self.plain: dict[str, list[Any]] = {}
        self.arrays: dict[str, tuple[np.ndarray, np.ndarray, int]] = {}
        for name in table.column_names:
            column = table.column(name).combine_chunks()
            if pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type):
                if pa.types.is_list(column.type):
                    offsets, child = column.offsets.to_numpy(), column.values
                else:
                    offsets = np.arange(self.n + 1) * column.type.list_size
                    child = column.flatten()
                width = 1
                if pa.types.is_fixed_size_list(child.type):
                    width, child = child.type.list_size, child.flatten()
                self.arrays[name] = (offsets, child.to_numpy(zero_copy_only=False), width)
            else:
                self.plain[name] = column.to_pylist()

    def __getitem__(self, row: int) -> dict[str, Any]:
        values = {name: column[row] for name, column in self.plain.items()}
        for name, (offsets, flat, width) in self.arrays.items():
            part = flat[offsets[row] * width:offsets[row + 1] * width]
            values[name] = part.reshape(-1, width) if width > 1 else part
        return values


def _draw(count: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` indices of `count` items, without repeats where there are enough."""
    return rng.choice(count, size=n, replace=count < n)


@dataclass(frozen=True)
class PointDraws:
    """What a view draws each step: how many points, the texture points' jitter (bounding
    radii) and the crop box's (share of its side; 0: the exact crop of inference)."""

    query_points: int
    surface_points: int
    surface_jitter: float
    crop_jitter: float = 0.0


def view_example(view: dict[str, Any], samples: dict[str, Any], size: int, margin: float,
                 draws: PointDraws, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One view's input and points (see ReconBatch), its points drawn with `rng`."""
    image, camera, cropped = view_input(view, size, margin, draws.crop_jitter, rng)
    query = np.asarray(samples["query_points"], dtype=np.float64)
    occupancy = np.asarray(samples["occupancy"], dtype=np.float32)
    chosen = _draw(len(query), draws.query_points, rng)
    surface = np.asarray(samples["surface_points"], dtype=np.float64)
    colours = np.asarray(samples["surface_rgb"], dtype=np.float32)
    picked = _draw(len(surface), draws.surface_points, rng)
    jitter = rng.normal(size=(len(picked), 3)) * draws.surface_jitter * samples["radius"]
    return {
        "image": image,
        "points": to_ndc(query[chosen], cropped, camera.distance).astype(np.float32),
        "occupancy": occupancy[chosen],
        "surface": to_ndc(surface[picked] + jitter, cropped, camera.distance).astype(np.float32),
        "colours": colours[picked],
    }


class ViewExamples(Protocol):
    """How a reconstructor turns a view (and its mesh's samples row) into training arrays and
    stacks them into its batch type."""

    view_columns: list[str]
    needs_samples: bool

    def __call__(self, view: dict[str, Any], samples: dict[str, Any] | None,
                 rng: np.random.Generator) -> dict[str, np.ndarray]: ...

    def batch(self, sample_ids: list[str], arrays: dict[str, Tensor]) -> Any: ...


@dataclass(frozen=True)
class PointExamples:
    """PIFu's examples: a view's input and its points (see `view_example`)."""

    size: int
    margin: float
    draws: PointDraws
    view_columns: list[str] = field(default_factory=lambda: list(VIEW_COLUMNS))
    needs_samples: bool = True

    def __call__(self, view: dict[str, Any], samples: dict[str, Any] | None,
                 rng: np.random.Generator) -> dict[str, np.ndarray]:
        return view_example(view, samples or {}, self.size, self.margin, self.draws, rng)

    def batch(self, sample_ids: list[str], arrays: dict[str, Tensor]) -> ReconBatch:
        return ReconBatch(sample_ids, *(arrays[k] for k in ("image", "points", "occupancy",
                                                            "surface", "colours")))


class ReconStream(IterableDataset):
    """Batches of one split's views, for a DataLoader with `batch_size=None`.

    Parameters
    ----------
    render_dirs
        One or more `DATA/render` folders; samples, where the examples need them, are read
        from each sibling `DATA/recon_samples`.
    split, views, max_elevation
        Which views (see `index_views`).
    examples
        What a view becomes (`PointExamples` for PIFu, `LayerExamples` for the layers).
    batch_size, seed, shuffle, shuffle_buffer
        Views per batch; the seed of every order and draw; shuffling of row groups, views
        and a buffer of this many views (without shuffling, the order of the shards).
    """

    def __init__(self, render_dirs: Path | Sequence[Path], split: str, examples: ViewExamples,
                 batch_size: int, seed: int = 0, shuffle: bool = True,
                 shuffle_buffer: int = 64, views: str = "orthographic",
                 max_elevation: float = 90.0) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError("batch_size must be at least 1")
        self.index = index_views(render_dirs, split, views, need_samples=examples.needs_samples,
                                 max_elevation=max_elevation)
        self.examples = examples
        self.batch_size, self.seed = batch_size, seed
        self.shuffle, self.shuffle_buffer = shuffle, max(1, shuffle_buffer)
        self.epoch, self.skip = 0, 0

    def set_epoch(self, epoch: int, skip_batches: int = 0) -> None:
        """Select the epoch to stream, starting after its first `skip_batches` batches."""
        self.epoch, self.skip = epoch, skip_batches

    def epoch_batches(self, epoch: int) -> list[list[tuple[int, int]]]:
        """The epoch's batches of (view group, row) references."""
        sequence = stream_order(self.index.groups, self.shuffle,
                                np.random.default_rng([_ORDER, self.seed, epoch]))
        if self.shuffle:
            sequence = buffer_shuffle(sequence, self.shuffle_buffer,
                                      np.random.default_rng([_BUFFER, self.seed, epoch]))
        return [sequence[i:i + self.batch_size]
                for i in range(0, len(sequence), self.batch_size)]

    def batches_per_epoch(self) -> int:
        """Batches per epoch (the same every epoch)."""
        return len(self.epoch_batches(0))

    def __iter__(self) -> Iterator[Any]:
        info = get_worker_info()
        worker, workers = (0, 1) if info is None else (info.id, info.num_workers)
        batches = self.epoch_batches(self.epoch)
        views = RowGroupCache(_Rows, self.examples.view_columns, 4)
        samples = RowGroupCache(_Rows, SAMPLE_COLUMNS, 8)
        groups = self.index.groups
        for b in range(self.skip + worker, len(batches), workers):
            rng = np.random.default_rng([_BATCH, self.seed, self.epoch, b])
            examples, ids = [], []
            for g, r in batches[b]:
                view = views.get(groups[g].path, groups[g].index)[r]
                mesh = None
                if self.examples.needs_samples:
                    path, group, row = self.index.samples[view["source_sha256"]]
                    mesh = samples.get(path, group)[row]
                examples.append(self.examples(view, mesh, rng))
                ids.append(view["sample_id"])
            yield self.examples.batch(ids, {key: torch.from_numpy(np.stack([e[key] for e in
                                                                            examples]))
                                            for key in examples[0]})
