"""The Laplacian Learning Network (paper Sec. 3.2-3.3): per-point features, pair heads for
L_ij = alpha(g) * phi(g) over point pairs, and an inverse-mass head.

One encoder pass per batch gives every point's feature; every pair and every mass of every shape
is then predicted from those features at once (the public code reruns the encoder for each
reference point). Each unordered pair {i, j} is evaluated once and its value scattered to both
(i, j) and (j, i), so the predicted L is exactly symmetric, not merely up to float rounding.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from pipelines.laplacian.pointtransformer import Level, PointTransformer
from schemas.options import option

# How the pair feature g = (gamma1(p_i, p_j), gamma2(f_i, f_j)) is built (paper Table 4):
# "ad_em": gamma1 = absolute difference (AD), gamma2 = element-wise multiplication (EM), the
# paper's choice; "em_only" / "ad_only": one symmetric function, EM or AD, for both parts.
PAIR_FEATURES = ("ad_em", "em_only", "ad_only")
# The inverse-mass head: "log" (this project's default) or "sigmoid" (the paper's).
MASS_HEADS = ("log", "sigmoid")


@dataclass(frozen=True)
class ModelConfig:
    """Everything that fixes the network's architecture (stored in every checkpoint).

    Attributes
    ----------
    channels, blocks, k_encoder, ratio, share
        Point Transformer widths per level (finest first; channels[0] is the per-point feature
        width), encoder blocks per level, attention/pooling neighbourhood, kept share of points
        per level, channels per shared attention weight.
    head_widths, dropout, negative_slope
        Hidden widths of the alpha, phi and omega MLPs (each ends in a width-1 layer), their
        dropout and LeakyReLU slope.
    pair_feature
        One of PAIR_FEATURES.
    use_alpha
        False is the "no alpha" ablation: L_ij = phi(g) with no edge weight and no W loss.
    mass_head
        One of MASS_HEADS. Normalized M^-1 is heavy-tailed (median 0.1-0.17, 99th percentile
        11-15, max up to 100 on fTetWild bodies): an L1 loss on the linear scale pulls a
        bounded head to the median. "log" predicts log M^-1, trained with an L1 loss that
        ignores a per-shape constant (BBW does not see the scale), and exponentiates.
    inv_mass_range
        The sigmoid head is scaled to (0, inv_mass_range): normalized inverse masses (divided by
        the shape's mean) exceed 1 at small boundary cells, beyond a bare sigmoid's reach.
    k_pairs
        KNN pairs per point that the network is trained and queried on.
    """

    channels: tuple[int, ...] = field(default=(64, 64, 128, 256, 512), metadata=option(
        "encoder widths per level, e.g. 64,64,128", sep=","))
    blocks: tuple[int, ...] = field(default=(1, 1, 1, 1, 1), metadata=option(
        "encoder blocks per level, e.g. 1,1,1", sep=","))
    k_encoder: int = field(default=16, metadata=option("neighbours of attention and pooling"))
    ratio: float = 0.25
    share: int = 8
    head_widths: tuple[int, ...] = field(default=(128, 256), metadata=option(
        "hidden widths of the MLP heads", sep=","))
    dropout: float = field(default=0.5, metadata=option("dropout of the MLP heads"))
    negative_slope: float = 0.2
    pair_feature: str = field(default="ad_em", metadata=option(
        "ad_em: |p_i - p_j| and f_i * f_j (paper); ablations em_only / ad_only use "
        "element-wise product / absolute difference for both", choices=PAIR_FEATURES))
    use_alpha: bool = field(default=True, metadata=option(
        "ablation: L_ij = phi(g) without the edge weight alpha", flag="--no-alpha"))
    mass_head: str = field(default="log", metadata=option(
        "log: omega predicts log M^-1 up to a per-shape constant (spans the five orders of "
        "magnitude of fTetWild masses); sigmoid: the paper's bounded head", choices=MASS_HEADS))
    inv_mass_range: float = field(default=16.0, metadata=option(
        "upper bound of predicted M^-1 (sigmoid mass head only)"))
    k_pairs: int = field(default=32, metadata=option(
        "KNN pairs per point (must match the shards)"))

    def __post_init__(self) -> None:
        if self.pair_feature not in PAIR_FEATURES:
            raise ValueError(f"pair_feature must be one of {PAIR_FEATURES}, "
                             f"got {self.pair_feature!r}")
        if self.mass_head not in MASS_HEADS:
            raise ValueError(f"mass_head must be one of {MASS_HEADS}, got {self.mass_head!r}")
        if len(self.blocks) != len(self.channels):
            raise ValueError("blocks needs one entry per level of channels")

    def to_json(self) -> str:
        """The config as a JSON string (what checkpoints store)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ModelConfig:
        """Rebuild from a dict of field values (lists become the tuples the fields hold)."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown model config fields: {sorted(unknown)}")
        values = {"mass_head": "sigmoid", **values}  # checkpoints from before the log head
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


class Prediction(NamedTuple):
    """Network outputs for a concatenated batch: L [R, k] and W [R, k] at the queried pairs
    (W is None without alpha) and the inverse mass [N], all in normalized label units; the log
    mass head also gives log M^-1 [N] (defined up to a per-shape constant), and a model with
    alpha gives phi [R, k], the value L would have at a full edge (L = W * phi)."""

    L: Tensor
    W: Tensor | None
    inv_mass: Tensor
    log_inv_mass: Tensor | None = None
    phi: Tensor | None = None


def mlp_head(c_in: int, widths: tuple[int, ...], dropout: float, slope: float,
             sigmoid: bool) -> nn.Sequential:
    """Batch norm of the input, hidden layers of linear, batch norm, LeakyReLU and dropout,
    then one linear output.

    The input norm puts |p_i - p_j| (about the KNN spacing, ~1e-2 in the unit sphere) on the
    scale of the feature products; without it the most telling cue for W is learned slowly.
    """
    layers: list[nn.Module] = [nn.BatchNorm1d(c_in)]
    for width in widths:
        layers += [nn.Linear(c_in, width), nn.BatchNorm1d(width), nn.LeakyReLU(slope),
                   nn.Dropout(dropout)]
        c_in = width
    layers.append(nn.Linear(c_in, 1))
    if sigmoid:
        layers.append(nn.Sigmoid())
    return nn.Sequential(*layers)


def pair_feature(kind: str, p_i: Tensor, p_j: Tensor, f_i: Tensor, f_j: Tensor) -> Tensor:
    """g = (gamma1(p_i, p_j), gamma2(f_i, f_j)): symmetric in i and j for every kind."""
    if kind == "ad_em":
        return torch.cat([(p_i - p_j).abs(), f_i * f_j], dim=1)
    if kind == "em_only":
        return torch.cat([p_i * p_j, f_i * f_j], dim=1)
    return torch.cat([(p_i - p_j).abs(), (f_i - f_j).abs()], dim=1)


def unordered_pairs(rows: Tensor, partners: Tensor, n: int) -> tuple[Tensor, Tensor, Tensor]:
    """The distinct unordered pairs {i, j} among the queried (rows[r], partners[r, s]).

    Returns the smaller and larger point index of each distinct pair and, for every queried
    slot [R, k], the position of its pair in that list. `n` is the number of points.
    """
    i = rows.unsqueeze(1).expand_as(partners)
    keys = torch.minimum(i, partners) * n + torch.maximum(i, partners)
    distinct, slot = torch.unique(keys.reshape(-1), return_inverse=True)
    return distinct // n, distinct % n, slot.reshape(partners.shape)


class LaplacianNet(nn.Module):
    """Point Transformer features, then alpha/phi pair heads and the omega mass head."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = PointTransformer(
            config.channels, config.blocks, config.k_encoder, config.ratio, config.share
        )
        width = 3 + config.channels[0]
        head = (config.head_widths, config.dropout, config.negative_slope)
        self.phi = mlp_head(width, *head, sigmoid=False)
        self.alpha = mlp_head(width, *head, sigmoid=True) if config.use_alpha else None
        self.omega = mlp_head(width, *head, sigmoid=config.mass_head == "sigmoid")
        if config.mass_head == "sigmoid":
            # Start at the mean normalized inverse mass (1) rather than inv_mass_range / 2.
            nn.init.constant_(self.omega[-2].bias, -math.log(config.inv_mass_range - 1.0))

    def forward(
        self,
        points: Tensor,
        offsets: Tensor,
        rows: Tensor,
        partners: Tensor,
        levels: list[Level] | None = None,
    ) -> Prediction:
        """Predict L and W at pairs (rows[r], partners[r, s]) and every point's inverse mass.

        Parameters
        ----------
        points
            [N, 3] concatenated point clouds.
        offsets
            [B + 1] start of each cloud in `points`, then N.
        rows
            [R] global indices of the points whose pairs are queried (all N at inference;
            training may query a subset to bound the cost of the pair heads).
        partners
            [R, k] global indices of each queried point's pair partners.
        levels
            The encoder's sampling plan for this batch, if already computed (data workers can).
        """
        features = self.encoder(points, offsets, levels)
        low, high, slot = unordered_pairs(rows, partners, len(points))
        g = pair_feature(self.config.pair_feature, points[low], points[high],
                         features[low], features[high])
        phi = self.phi(g).squeeze(1)
        value, weight = phi, None
        if self.alpha is not None:
            weight = self.alpha(g).squeeze(1)
            value = phi * weight
        pairs = {"L": value[slot], "W": None if weight is None else weight[slot],
                 "phi": None if weight is None else phi[slot]}
        omega = self.omega(torch.cat([points, features], dim=1)).squeeze(1)
        if self.config.mass_head == "log":
            return Prediction(**pairs, inv_mass=torch.exp(omega), log_inv_mass=omega)
        return Prediction(**pairs, inv_mass=omega * self.config.inv_mass_range)
