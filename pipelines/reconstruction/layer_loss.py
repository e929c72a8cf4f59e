"""The layered reconstructor's loss, after PeeledHuman (Jinka et al., 3DV 2020).

Terms, each a mean over what it is defined on:
- depth: L1 on the layers' depths where the truth has a hit, layers 2..K weighted up;
- hit: binary cross-entropy of every layer's hit logit against the truth's hits;
- gradient: L1 on horizontal and vertical depth differences between neighbouring pixels that
  both hit the same layer (keeps surfaces smooth without blurring silhouettes);
- chamfer: symmetric Chamfer distance between back-projected predicted and true layer points
  (all layers of a view together; predicted points where the truth hits), which lets a layer
  match a surface a pixel away instead of averaging across depth jumps;
- albedo: L1 on the layers' albedo where the truth hits;
- relief: the depth L1 after removing from every layer of a view the plane (a x + b y + c) that
  best fits its front layer's error: blind to how the view is tilted and offset in depth, which
  an orthographic image barely shows, so that the error of the relief is not drowned by it.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional

from pipelines.reconstruction.config import LayeredTrainConfig
from pipelines.reconstruction.layer_targets import LayerBatch
from pipelines.reconstruction.layered_model import LayeredModel, Layers


def _masked_mean(values: Tensor, weights: Tensor) -> Tensor:
    return (values * weights).sum() / weights.sum().clamp_min(1.0)


def _pixel_grid(like: Tensor) -> tuple[Tensor, Tensor]:
    """x and y (S, S) of the pixel centres of maps shaped like `like` (..., S, S), in [-1, 1]
    as `grid_sample` with align_corners=False."""
    size = like.shape[-1]
    axis = (torch.arange(size, dtype=like.dtype, device=like.device) + 0.5) * (2.0 / size) - 1
    y, x = torch.meshgrid(axis, axis, indexing="ij")
    return x, y


def layer_points(depth: Tensor) -> Tensor:
    """Normalized-frame points (B, K, S, S, 3) of depth layers (B, K, S, S) on the output grid
    (`_pixel_grid`)."""
    x, y = _pixel_grid(depth)
    shape = depth.shape
    return torch.stack([x.expand(shape), y.expand(shape), depth], dim=-1)


def chamfer(predicted: Tensor, truth: Tensor, valid: Tensor, count: int,
            generator: torch.Generator) -> Tensor:
    """Mean symmetric Chamfer distance over views between predicted and true points
    (B, K, S, S, 3) at `count` random valid pixels-and-layers of each view."""
    distances = []
    for ours, theirs, where in zip(predicted, truth, valid, strict=True):
        index = torch.nonzero(where.reshape(-1)).squeeze(1)
        if index.numel() == 0:
            continue
        pick = index[torch.randint(index.numel(), (count,), generator=generator)]
        a, b = ours.reshape(-1, 3)[pick], theirs.reshape(-1, 3)[pick]
        pair = torch.cdist(a, b)
        distances.append(pair.min(dim=1).values.mean() + pair.min(dim=0).values.mean())
    return torch.stack(distances).mean() / 2 if distances else predicted.sum() * 0.0


def plane_free(residual: Tensor, valid: Tensor) -> Tensor:
    """Depth residuals (B, K, S, S) less, per view, the least-squares plane of the front
    layer's residual where it is `valid` (B, K, S, S)."""
    size = residual.shape[-1]
    x, y = _pixel_grid(residual)
    basis = torch.stack([x, y, torch.ones_like(x)]).reshape(3, -1)
    front = valid[:, 0].reshape(len(residual), -1)
    normal = torch.einsum("bn,in,jn->bij", front, basis, basis)
    normal = normal + 1e-6 * torch.eye(3, dtype=residual.dtype, device=residual.device)
    moment = torch.einsum("bn,in,bn->bi", front, basis, residual[:, 0].reshape(len(residual), -1))
    coefficients = torch.linalg.solve(normal, moment)
    plane = (coefficients @ basis).reshape(len(residual), 1, size, size)
    return residual - plane


def layer_loss(model: LayeredModel, batch: LayerBatch, config: LayeredTrainConfig,
               generator: torch.Generator | None = None) -> dict[str, Tensor]:
    """Loss terms of a batch (see the module docstring) and the hit IoU of the layers."""
    out: Layers = model(batch.images)
    valid = batch.hits
    weight = torch.ones_like(valid)
    weight[:, 1:] = config.occluded_weight
    depth = _masked_mean((out.depth - batch.depth).abs(), valid * weight)
    hit = functional.binary_cross_entropy_with_logits(out.hit_logits, valid)
    gradient = out.depth.new_zeros(())
    for axis in (-1, -2):
        both = valid.narrow(axis, 1, valid.shape[axis] - 1) * valid.narrow(
            axis, 0, valid.shape[axis] - 1)
        step_ours = torch.diff(out.depth, dim=axis)
        step_truth = torch.diff(batch.depth, dim=axis)
        gradient = gradient + _masked_mean((step_ours - step_truth).abs(), both)
    generator = generator or torch.Generator().manual_seed(0)
    distance = chamfer(layer_points(out.depth), layer_points(batch.depth), valid > 0,
                       config.chamfer_points, generator)
    albedo = _masked_mean((out.albedo - batch.albedo).abs().mean(dim=2), valid)
    relief = _masked_mean(plane_free(out.depth - batch.depth, valid).abs(), valid * weight)
    total = (depth + config.lambda_hit * hit + config.lambda_gradient * gradient
             + config.lambda_chamfer * distance + config.lambda_albedo * albedo
             + config.lambda_relief * relief)
    predicted, truth = out.hit_logits.detach() > 0, valid > 0.5
    union = (predicted | truth).sum()
    iou = (predicted & truth).sum() / union if union > 0 else torch.ones(())
    return {"loss": total, "loss_depth": depth, "loss_hit": hit, "loss_gradient": gradient,
            "loss_chamfer": distance, "loss_albedo": albedo, "loss_relief": relief,
            "iou": iou.float()}
