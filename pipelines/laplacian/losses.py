"""The training objective (paper Eq. 6): L1 on L over the sampled pairs, lambda_w times L1 on
the edge weight W, lambda_m times L1 on the inverse mass (on log M^-1 for the log mass head).

The public code used squared errors instead; `kind="mse"` keeps that as an option, and
`row_relative` measures the L term relative to each row's scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional

from pipelines.laplacian.network import Prediction

LOSS_KINDS = ("l1", "mse")


@dataclass(frozen=True)
class LossWeights:
    """Weights of the three terms, the per-element error ("l1" or "mse"), the weight of the
    optional operator-action term (`action_error`; 0: off, as in the paper), and whether the L
    term is relative to each row's scale (`row_scaled`; False: the paper's absolute error)."""

    lambda_w: float = 100.0
    lambda_m: float = 1.0
    kind: str = "l1"
    lambda_action: float = 0.0
    row_relative: bool = False

    def __post_init__(self) -> None:
        if self.kind not in LOSS_KINDS:
            raise ValueError(f"loss kind must be one of {LOSS_KINDS}, got {self.kind!r}")


def _error(kind: str, prediction: Tensor, target: Tensor) -> Tensor:
    if kind == "l1":
        return functional.l1_loss(prediction, target)
    return functional.mse_loss(prediction, target)


def row_scaled(L_pred: Tensor, L: Tensor) -> tuple[Tensor, Tensor]:
    """Both L's rows divided by the target row's mean |L|, times the batch's mean of those
    scales: an error on them weighs every point alike, where the absolute error is led by the
    coarse parts of a shape.

    A cotangent L entry scales with the local edge length, so fine parts (thin limbs, tails)
    have small entries and little say in an absolute loss. Scales are floored at a tenth of
    the batch mean, for rows whose pairs are nearly all non-edges.
    """
    scale = L.abs().mean(dim=1, keepdim=True)
    mean = scale.mean().clamp_min(1e-12)
    factor = mean / scale.clamp_min(0.1 * mean)
    return L_pred * factor, L * factor


def centred_log_error(log_prediction: Tensor, target: Tensor, offsets: Tensor) -> Tensor:
    """Mean |(q_i - median_s q) - (log t_i - median_s log t)| over points i, medians taken per
    shape s: an L1 loss on log M^-1 blind to a per-shape constant, which BBW never sees."""
    log_target = torch.log(target.clamp_min(1e-12))
    errors = []
    for start, stop in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True):
        q, t = log_prediction[start:stop], log_target[start:stop]
        errors.append(((q - q.median()) - (t - t.median())).abs())
    return torch.cat(errors).mean()


def action_error(L_pred: Tensor, L: Tensor, points: Tensor, rows: Tensor,
                 partners: Tensor) -> Tensor:
    """Mean |sum_s (L'_is - L_is) (f(p_j) - f(p_i))| over queried points i and probe functions
    f: the coordinates and their degree-2 monomials.

    A loss on what the operator does to smooth functions rather than on its entries (as NeLo,
    TOG 2024, trains on L f): the cotangent L maps linear functions to zero at interior points,
    so errors that cancel on them cost nothing. Differences are divided by the row's mean pair
    distance, so a term is on the scale of L itself.
    """
    p_i, p_j = points[rows].unsqueeze(1), points[partners]
    a, b = torch.triu_indices(3, 3)
    probes = torch.cat([p_j - p_i, p_j[..., a] * p_j[..., b] - p_i[..., a] * p_i[..., b]], dim=2)
    spacing = (p_j - p_i).norm(dim=2).mean(dim=1).clamp_min(1e-12)
    action = ((L_pred - L).unsqueeze(2) * probes).sum(dim=1) / spacing.unsqueeze(1)
    return action.abs().mean()


def laplacian_loss(
    prediction: Prediction, L: Tensor, W: Tensor, inv_mass: Tensor, weights: LossWeights,
    offsets: Tensor | None = None, pairs: tuple[Tensor, Tensor, Tensor] | None = None,
) -> dict[str, Tensor]:
    """The weighted total and its terms, each a mean over the batch's pairs or points.

    Without an alpha head (the "no alpha" ablation) there is no W prediction and no W term. A
    log mass head's term is `centred_log_error`, which needs the batch's shape `offsets`; the
    action term (`lambda_action > 0`) needs `pairs` = (points, rows, partners).
    """
    if prediction.log_inv_mass is not None:
        if offsets is None:
            raise ValueError("the log mass head's loss needs the batch's shape offsets")
        loss_M = centred_log_error(prediction.log_inv_mass, inv_mass, offsets)
    else:
        loss_M = _error(weights.kind, prediction.inv_mass, inv_mass)
    L_pair = row_scaled(prediction.L, L) if weights.row_relative else (prediction.L, L)
    terms = {"loss_L": _error(weights.kind, *L_pair), "loss_M": loss_M}
    total = terms["loss_L"] + weights.lambda_m * terms["loss_M"]
    if prediction.W is not None:
        terms["loss_W"] = _error(weights.kind, prediction.W, W)
        total = total + weights.lambda_w * terms["loss_W"]
    if weights.lambda_action > 0:
        if pairs is None:
            raise ValueError("the action term needs the batch's points, rows and partners")
        terms["loss_action"] = action_error(prediction.L, L, *pairs)
        total = total + weights.lambda_action * terms["loss_action"]
    return {"loss": total, **terms}
