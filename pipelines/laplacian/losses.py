"""The training objective (paper Eq. 6): L1 on L over the sampled pairs, lambda_w times L1 on
the edge weight W, lambda_m times L1 on the inverse mass (on log M^-1 for the log mass head).

The public code used squared errors instead; `kind="mse"` keeps that as an option.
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
    """Weights of the three terms and the per-element error ("l1" or "mse")."""

    lambda_w: float = 100.0
    lambda_m: float = 1.0
    kind: str = "l1"

    def __post_init__(self) -> None:
        if self.kind not in LOSS_KINDS:
            raise ValueError(f"loss kind must be one of {LOSS_KINDS}, got {self.kind!r}")


def _error(kind: str, prediction: Tensor, target: Tensor) -> Tensor:
    if kind == "l1":
        return functional.l1_loss(prediction, target)
    return functional.mse_loss(prediction, target)


def centred_log_error(log_prediction: Tensor, target: Tensor, offsets: Tensor) -> Tensor:
    """Mean |(q_i - median_s q) - (log t_i - median_s log t)| over points i, medians taken per
    shape s: an L1 loss on log M^-1 blind to a per-shape constant, which BBW never sees."""
    log_target = torch.log(target.clamp_min(1e-12))
    errors = []
    for start, stop in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True):
        q, t = log_prediction[start:stop], log_target[start:stop]
        errors.append(((q - q.median()) - (t - t.median())).abs())
    return torch.cat(errors).mean()


def laplacian_loss(
    prediction: Prediction, L: Tensor, W: Tensor, inv_mass: Tensor, weights: LossWeights,
    offsets: Tensor | None = None,
) -> dict[str, Tensor]:
    """The weighted total and its three terms, each a mean over the batch's pairs or points.

    Without an alpha head (the "no alpha" ablation) there is no W prediction and no W term. A
    log mass head's term is `centred_log_error`, which needs the batch's shape `offsets`.
    """
    if prediction.log_inv_mass is not None:
        if offsets is None:
            raise ValueError("the log mass head's loss needs the batch's shape offsets")
        loss_M = centred_log_error(prediction.log_inv_mass, inv_mass, offsets)
    else:
        loss_M = _error(weights.kind, prediction.inv_mass, inv_mass)
    terms = {"loss_L": _error(weights.kind, prediction.L, L), "loss_M": loss_M}
    total = terms["loss_L"] + weights.lambda_m * terms["loss_M"]
    if prediction.W is not None:
        terms["loss_W"] = _error(weights.kind, prediction.W, W)
        total = total + weights.lambda_w * terms["loss_W"]
    return {"loss": total, **terms}
