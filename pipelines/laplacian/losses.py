"""The training objective (paper Eq. 6): L1 on L over the sampled pairs, lambda_w times L1 on
the edge weight W, lambda_m times L1 on the inverse mass.

The public code used squared errors instead; `kind="mse"` keeps that as an option.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def laplacian_loss(
    prediction: Prediction, L: Tensor, W: Tensor, inv_mass: Tensor, weights: LossWeights
) -> dict[str, Tensor]:
    """The weighted total and its three terms, each a mean over the batch's pairs or points.

    Without an alpha head (the "no alpha" ablation) there is no W prediction and no W term.
    """
    terms = {
        "loss_L": _error(weights.kind, prediction.L, L),
        "loss_M": _error(weights.kind, prediction.inv_mass, inv_mass),
    }
    total = terms["loss_L"] + weights.lambda_m * terms["loss_M"]
    if prediction.W is not None:
        terms["loss_W"] = _error(weights.kind, prediction.W, W)
        total = total + weights.lambda_w * terms["loss_W"]
    return {"loss": total, **terms}
