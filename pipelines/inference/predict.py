"""Inference with a trained Laplacian network: KNN pairs, L at those pairs and inverse masses
for one point cloud, in the normalized label units of training (L divided by the shape's mean
|L_ij| over edges, M^-1 by its mean). Bounded biharmonic weights do not change when A = L M^-1 L
is scaled, so these units serve BBW as they are.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from datagen.geometry.pairs import knn_pairs
from pipelines.laplacian.checkpoints import load_checkpoint
from pipelines.laplacian.network import LaplacianNet, ModelConfig


def load_model(checkpoint: Path, device: torch.device | str = "cpu") -> tuple[LaplacianNet,
                                                                              ModelConfig]:
    """The network of a checkpoint (weights-only loading), in eval mode on `device`."""
    state = load_checkpoint(checkpoint)
    config = ModelConfig.from_dict(json.loads(state["model_config"]))
    model = LaplacianNet(config)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[1].strip() if "\n" in str(exc) else str(exc)
        raise ValueError(f"{checkpoint}: weights do not fit its model config ({first})") from exc
    return model.to(device).eval(), config


@torch.no_grad()
def predict_pairs(
    model: LaplacianNet, points: np.ndarray, k: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predict L at each point's k nearest neighbours and every inverse mass.

    Parameters
    ----------
    model
        From `load_model`.
    points
        [n, 3] in the normalized frame of the supervision shards (unit bounding sphere about
        the bounding-box centre).
    k
        Pairs per point; the model's `k_pairs` (its training KNN size) when None.

    Returns
    -------
    knn : [n, k] int64, L_pairs : [n, k] float32 (L at (i, knn[i, s]); exactly equal for
    (i, j) and (j, i) when both are listed), inv_mass : [n] float32.
    """
    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be [n, 3], got shape {points.shape}")
    knn = knn_pairs(points, model.config.k_pairs if k is None else k)
    device = next(model.parameters()).device
    model.eval()
    xyz = torch.from_numpy(points).to(device)
    offsets = torch.tensor([0, len(points)], device=device)
    rows = torch.arange(len(points), device=device)
    prediction = model(xyz, offsets, rows, torch.from_numpy(knn).to(device))
    return (knn, prediction.L.cpu().numpy().astype(np.float32),
            prediction.inv_mass.cpu().numpy().astype(np.float32))
