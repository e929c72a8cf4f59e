"""A Point Transformer encoder-decoder (Zhao et al., ICCV 2021) in plain PyTorch.

Point clouds of different sizes travel as one concatenated [N, 3] tensor with `offsets`
([B + 1], cumulative sizes), so no padding reaches the network. The geometry the network needs
(farthest point sampling, kNN, three-nearest interpolation) needs no custom CUDA kernels: on CPU
tensors it uses a KD-tree (napf) and fpsample, on other devices blocked torch tensor ops
(distance blocks and `topk`, a batched sampling loop); both give the same neighbours and samples
(ties aside). That geometry depends on the points alone, so `plan_levels` computes it once per
forward pass (or once in a data-loading worker) and every layer of a level reuses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import fpsample
import napf
import numpy as np
import torch
from torch import Tensor, nn

# Bound on the [queries, points] distance block kept in memory at once by the device search.
_KNN_BLOCK_ELEMENTS = 1 << 24


def segment_ids(offsets: Tensor) -> Tensor:
    """The shape index of every point of a concatenated batch."""
    sizes = offsets[1:] - offsets[:-1]
    return torch.repeat_interleave(torch.arange(len(sizes), device=offsets.device), sizes)


def _kd_tree_search(query: Tensor, ref: Tensor, k: int) -> Tensor:
    """Local indices [M, k] of the k nearest `ref` points of each query, nearest first (CPU).

    napf (nanoflann) searches in float64: float32 KD searches got neighbour pairs wrong.
    """
    if not len(query):
        return torch.empty(0, k, dtype=torch.long)
    threads = torch.get_num_threads()
    tree = napf.KDT(np.ascontiguousarray(ref.detach().numpy(), dtype=np.float64), nthread=threads)
    queries = np.ascontiguousarray(query.detach().numpy(), dtype=np.float64)
    _, idx = tree.knn_search(queries, k, nthread=threads)
    return torch.from_numpy(idx.astype(np.int64))


def _block_search(query: Tensor, ref: Tensor, k: int) -> Tensor:
    """Local indices [M, k] of the k nearest `ref` points of each query, nearest first.

    Squared distances of blocks of queries to all of `ref` (at most _KNN_BLOCK_ELEMENTS at
    once), then `topk`. Written out per coordinate rather than with `torch.cdist`: its matrix
    product mode loses precision at small distances (a point's distance to itself comes out
    up to ~5e-4 in the unit ball, not 0) and its exact mode runs one GPU thread block per pair.
    """
    block = max(1, _KNN_BLOCK_ELEMENTS // len(ref))
    found = [torch.empty(0, k, dtype=torch.long, device=query.device)]
    for start in range(0, len(query), block):
        q = query[start : start + block]
        d = sum((q[:, c, None] - ref[None, :, c]).square() for c in range(query.shape[1]))
        found.append(d.topk(k, dim=1, largest=False).indices)
    return torch.cat(found)


def knn(
    query: Tensor, query_offsets: Tensor, ref: Tensor, ref_offsets: Tensor, k: int
) -> tuple[Tensor, Tensor]:
    """The k nearest `ref` points of every `query` point within the same shape.

    Returns global indices into `ref` [M, k], nearest first, and the distances [M, k]. A query
    point that is also a reference point finds itself (or a duplicate of itself) first. CPU
    tensors are searched with a KD-tree, others in bounded blocks of brute-force distances; the
    two find the same neighbours (ties aside), and the distances are recomputed from the points
    found, so they agree too.
    """
    search = _kd_tree_search if query.device.type == "cpu" else _block_search
    indices = []
    for b in range(len(query_offsets) - 1):
        q0, q1 = int(query_offsets[b]), int(query_offsets[b + 1])
        r0, r1 = int(ref_offsets[b]), int(ref_offsets[b + 1])
        if r1 - r0 < k:
            raise ValueError(f"shape {b} has {r1 - r0} points at some level, fewer than k={k}")
        indices.append(search(query[q0:q1], ref[r0:r1], k).to(query.device) + r0)
    idx = torch.cat(indices)
    return idx, (ref[idx] - query.unsqueeze(1)).norm(dim=-1)


def _fps_native(points: Tensor, offsets: Tensor, counts: Tensor) -> Tensor:
    """`farthest_point_sampling` of CPU tensors, one shape at a time through fpsample.

    Its vanilla FPS does the same float32 arithmetic as `_fps_loop` and so picks the same points
    (among equally far points it may pick another one), ~5x faster at 20k points. Its bucket /
    KD-tree variants would be faster still but ignore the start point (fpsample 1.0.2).
    """
    cloud = points.detach().numpy()
    bounds = zip(offsets[:-1].tolist(), offsets[1:].tolist(), counts.tolist(), strict=True)
    return torch.cat([
        torch.from_numpy(fpsample.fps_sampling(cloud[a:b], m, start_idx=0).astype(np.int64)) + a
        for a, b, m in bounds
    ])


def _fps_loop(points: Tensor, offsets: Tensor, counts: Tensor) -> Tensor:
    """`farthest_point_sampling` in torch ops, for any device.

    All shapes advance together on a padded [B, n_max] distance table (padding rows hold -1 so
    they are never picked), so the loop runs max(counts) times whatever the batch size.
    """
    sizes = offsets[1:] - offsets[:-1]
    batch, n_max, m_max = len(sizes), int(sizes.max()), int(counts.max())
    seg = segment_ids(offsets)
    local = torch.arange(len(points), device=points.device) - offsets[seg]
    padded = points.new_zeros(batch, n_max, 3)
    padded[seg, local] = points
    nearest = points.new_full((batch, n_max), -1.0)
    nearest[seg, local] = torch.inf
    rows = torch.arange(batch, device=points.device)
    chosen = torch.zeros(batch, m_max, dtype=torch.long, device=points.device)
    far = torch.zeros(batch, dtype=torch.long, device=points.device)
    for t in range(m_max):
        chosen[:, t] = far
        step = ((padded - padded[rows, far].unsqueeze(1)) ** 2).sum(-1)
        nearest = torch.minimum(nearest, step)
        far = nearest.argmax(dim=1)
    keep = torch.arange(m_max, device=points.device) < counts.unsqueeze(1)
    return (chosen + offsets[:-1].unsqueeze(1))[keep]


def farthest_point_sampling(points: Tensor, offsets: Tensor, counts: Tensor) -> Tensor:
    """Global indices of `counts[b]` farthest-point samples of each shape, starting from the
    shape's first point.

    fpsample on CPU, a torch loop elsewhere: the same samples (ties aside), O(N) memory and
    O(N * counts) time either way.
    """
    sample = _fps_native if points.device.type == "cpu" else _fps_loop
    return sample(points, offsets, counts)


@dataclass
class Level:
    """One resolution of the hierarchy: its points and the index structures its layers use.

    `neighbours` are each point's k nearest points of the same level (attention);
    `down_neighbours` (each point's k nearest finer points, for pooling) and `up_idx` /
    `up_weights` (three nearest points of this level for each finer point, for interpolation)
    are None on the finest level.
    """

    points: Tensor
    offsets: Tensor
    neighbours: Tensor
    down_neighbours: Tensor | None = None
    up_idx: Tensor | None = None
    up_weights: Tensor | None = None


@torch.no_grad()
def plan_levels(
    points: Tensor, offsets: Tensor, n_levels: int, k: int, ratio: float
) -> list[Level]:
    """Sample the hierarchy of a concatenated batch and find every neighbourhood it needs.

    Each coarser level keeps `ratio` of the finer level's points by farthest point sampling, but
    never fewer than k, so that every kNN below has k candidates.
    """
    sizes = offsets[1:] - offsets[:-1]
    if int(sizes.min()) < k:
        raise ValueError(f"a point cloud has {int(sizes.min())} points; the encoder needs >= {k}")
    finest = Level(points, offsets, knn(points, offsets, points, offsets, k)[0])
    levels = [finest]
    for _ in range(1, n_levels):
        fine = levels[-1]
        fine_sizes = fine.offsets[1:] - fine.offsets[:-1]
        counts = torch.clamp((fine_sizes.double() * ratio).long(), min=k).minimum(fine_sizes)
        idx = farthest_point_sampling(fine.points, fine.offsets, counts)
        coarse_points = fine.points[idx]
        coarse_offsets = torch.cat([offsets.new_zeros(1), torch.cumsum(counts, 0)])
        up_idx, up_dist = knn(fine.points, fine.offsets, coarse_points, coarse_offsets, 3)
        inverse = 1.0 / (up_dist + 1e-8)
        levels.append(
            Level(
                points=coarse_points,
                offsets=coarse_offsets,
                neighbours=knn(coarse_points, coarse_offsets, coarse_points, coarse_offsets, k)[0],
                down_neighbours=knn(coarse_points, coarse_offsets, fine.points, fine.offsets, k)[0],
                up_idx=up_idx,
                up_weights=inverse / inverse.sum(dim=1, keepdim=True),
            )
        )
    return levels


def _per_pair(module: nn.Module, x: Tensor) -> Tensor:
    """Apply a point-wise module (with batch norm) to [N, k, C] pair tensors."""
    n, k, _ = x.shape
    return module(x.reshape(n * k, -1)).reshape(n, k, -1)


def _linear_bn_relu(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out, bias=False), nn.BatchNorm1d(c_out), nn.ReLU())


class PointTransformerLayer(nn.Module):
    """Vector self-attention over each point's kNN with a learned relative position encoding.

    Attention weights have `channels / share` entries, each shared by `share` channel groups, as
    in the original design, which keeps the attention MLP small.
    """

    def __init__(self, channels: int, share: int = 8) -> None:
        super().__init__()
        if channels % share:
            raise ValueError(f"channels {channels} must be a multiple of share {share}")
        self.share = share
        self.query = nn.Linear(channels, channels)
        self.key = nn.Linear(channels, channels)
        self.value = nn.Linear(channels, channels)
        self.position = nn.Sequential(
            nn.Linear(3, 3), nn.BatchNorm1d(3), nn.ReLU(), nn.Linear(3, channels)
        )
        width = channels // share
        self.attention = nn.Sequential(
            nn.BatchNorm1d(channels),
            nn.ReLU(),
            nn.Linear(channels, width),
            nn.BatchNorm1d(width),
            nn.ReLU(),
            nn.Linear(width, width),
        )

    def forward(self, x: Tensor, points: Tensor, neighbours: Tensor) -> Tensor:
        n, k = neighbours.shape
        relative = _per_pair(self.position, points[neighbours] - points.unsqueeze(1))
        keys = self.key(x)[neighbours]
        values = self.value(x)[neighbours] + relative
        logits = _per_pair(self.attention, keys - self.query(x).unsqueeze(1) + relative)
        weights = torch.softmax(logits, dim=1)
        grouped = values.reshape(n, k, self.share, -1) * weights.unsqueeze(2)
        return grouped.sum(dim=1).reshape(n, -1)


class PointTransformerBlock(nn.Module):
    """Residual bottleneck: linear, attention layer, linear, each followed by batch norm."""

    def __init__(self, channels: int, share: int = 8) -> None:
        super().__init__()
        self.enter = _linear_bn_relu(channels, channels)
        self.layer = PointTransformerLayer(channels, share)
        self.norm = nn.Sequential(nn.BatchNorm1d(channels), nn.ReLU())
        self.leave = nn.Sequential(nn.Linear(channels, channels, bias=False),
                                   nn.BatchNorm1d(channels))

    def forward(self, x: Tensor, level: Level) -> Tensor:
        y = self.norm(self.layer(self.enter(x), level.points, level.neighbours))
        return torch.relu(x + self.leave(y))


class TransitionDown(nn.Module):
    """Features of the sampled points: max over their k finer neighbours of an MLP applied to
    (relative position, neighbour feature)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.mlp = _linear_bn_relu(c_in + 3, c_out)

    def forward(self, x: Tensor, fine: Level, coarse: Level) -> Tensor:
        nbr = coarse.down_neighbours
        relative = fine.points[nbr] - coarse.points.unsqueeze(1)
        return _per_pair(self.mlp, torch.cat([relative, x[nbr]], dim=-1)).amax(dim=1)


class TransitionUp(nn.Module):
    """Finer-level features: inverse-distance interpolation of the three nearest coarse
    features plus a lateral projection of the encoder's skip features."""

    def __init__(self, c_coarse: int, c_fine: int) -> None:
        super().__init__()
        self.up = _linear_bn_relu(c_coarse, c_fine)
        self.lateral = _linear_bn_relu(c_fine, c_fine)

    def forward(self, coarse_x: Tensor, skip: Tensor, coarse: Level) -> Tensor:
        up = self.up(coarse_x)[coarse.up_idx]
        return self.lateral(skip) + (up * coarse.up_weights.unsqueeze(-1)).sum(dim=1)


class GlobalContext(nn.Module):
    """Bottom of the decoder: each point's feature joined with its shape's mean feature."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.summary = nn.Sequential(nn.Linear(channels, channels), nn.ReLU())
        self.mix = _linear_bn_relu(2 * channels, channels)

    def forward(self, x: Tensor, level: Level) -> Tensor:
        seg = segment_ids(level.offsets)
        sizes = (level.offsets[1:] - level.offsets[:-1]).unsqueeze(1).to(x.dtype)
        mean = x.new_zeros(len(sizes), x.shape[1]).index_add_(0, seg, x) / sizes
        return self.mix(torch.cat([x, self.summary(mean)[seg]], dim=1))


class PointTransformer(nn.Module):
    """U-shaped Point Transformer: per-point features of width `channels[0]`.

    Parameters
    ----------
    channels
        Feature width of each level, finest first; one level per entry.
    blocks
        Point Transformer blocks per level in the encoder (the decoder uses one per level).
    k
        Neighbourhood size of attention and pooling.
    ratio
        Share of points kept from one level to the next.
    share
        Channels sharing one attention weight.
    """

    def __init__(
        self,
        channels: tuple[int, ...],
        blocks: tuple[int, ...],
        k: int = 16,
        ratio: float = 0.25,
        share: int = 8,
    ) -> None:
        super().__init__()
        if len(blocks) != len(channels):
            raise ValueError("give one encoder block count per level")
        self.k, self.ratio, self.n_levels = k, ratio, len(channels)
        self.stem = _linear_bn_relu(3, channels[0])
        self.down = nn.ModuleList(
            TransitionDown(channels[i - 1], channels[i]) for i in range(1, len(channels))
        )
        self.encoder = nn.ModuleList(
            nn.ModuleList(PointTransformerBlock(c, share) for _ in range(n))
            for c, n in zip(channels, blocks, strict=True)
        )
        self.context = GlobalContext(channels[-1])
        self.up = nn.ModuleList(
            TransitionUp(channels[i + 1], channels[i]) for i in range(len(channels) - 1)
        )
        self.decoder = nn.ModuleList(PointTransformerBlock(c, share) for c in channels)

    def plan(self, points: Tensor, offsets: Tensor) -> list[Level]:
        """The sampling hierarchy and neighbourhoods this encoder uses for a batch."""
        return plan_levels(points, offsets, self.n_levels, self.k, self.ratio)

    def forward(self, points: Tensor, offsets: Tensor, levels: list[Level] | None = None) -> Tensor:
        """Per-point features [N, channels[0]] of a concatenated batch of point clouds."""
        levels = self.plan(points, offsets) if levels is None else levels
        skips = []
        x = self.stem(points)
        for i, level in enumerate(levels):
            if i:
                x = self.down[i - 1](x, levels[i - 1], level)
            for block in self.encoder[i]:
                x = block(x, level)
            skips.append(x)
        x = self.decoder[-1](self.context(x, levels[-1]), levels[-1])
        for i in range(self.n_levels - 2, -1, -1):
            x = self.up[i](x, skips[i], levels[i + 1])
            x = self.decoder[i](x, levels[i])
        return x
