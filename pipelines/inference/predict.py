"""Inference with a trained Laplacian network: KNN pairs, L at those pairs and inverse masses
for one point cloud, in the normalized label units of training (L divided by the shape's mean
|L_ij| over edges, M^-1 by its mean). Bounded biharmonic weights do not change when A = L M^-1 L
is scaled, so these units serve BBW as they are.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import torch

from datagen.geometry import knn_pairs
from pipelines.data.augment import turn_about_up
from pipelines.inference.assemble import RULES, assemble_laplacian, energy_matrix
from pipelines.laplacian.checkpoints import load_checkpoint, save_checkpoint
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


class PairPrediction(NamedTuple):
    """The network's output for one point cloud: KNN pairs [n, k] int64, L at them [n, k],
    the edge weights alpha at them [n, k] (None for a model without alpha), inverse masses [n],
    and phi [n, k], L at a full edge (L = W * phi; None without alpha)."""

    knn: np.ndarray
    L: np.ndarray
    W: np.ndarray | None
    inv_mass: np.ndarray
    phi: np.ndarray | None = None


@dataclass(frozen=True)
class InferenceSettings:
    """How predicted pairs become L (see `assemble_laplacian`); chosen on the validation split
    by `popout calibrate` and stored in the checkpoint under "inference"."""

    rule: str = "union"
    edge_threshold: float = 0.0
    forest_floor: float = 0.0
    rotations: int = 1

    def __post_init__(self) -> None:
        if self.rotations < 1:
            raise ValueError("the prediction needs at least 1 rotation")
        if self.rule not in RULES:
            raise ValueError(f"rule must be one of {RULES}, got {self.rule!r}")
        if not 0.0 <= self.edge_threshold < 1.0:
            raise ValueError("the edge threshold must lie in [0, 1)")
        if not 0.0 <= self.forest_floor <= 1.0:
            raise ValueError("the forest floor must lie in [0, 1]")


def inference_settings(checkpoint: Path) -> InferenceSettings:
    """The checkpoint's stored inference settings (the defaults if it has none)."""
    stored = load_checkpoint(checkpoint).get("inference")
    return InferenceSettings(**json.loads(stored)) if stored else InferenceSettings()


def store_inference_settings(checkpoint: Path, settings: InferenceSettings,
                             calibration: list[dict] | None = None) -> None:
    """Write `settings` (and the table they were chosen from) into the checkpoint, atomically."""
    state = load_checkpoint(checkpoint)
    state["inference"] = json.dumps(asdict(settings), sort_keys=True)
    if calibration is not None:
        state["calibration"] = json.dumps(calibration)
    save_checkpoint(checkpoint, state)


@torch.no_grad()
def predict_pairs(model: LaplacianNet, points: np.ndarray, k: int | None = None,
                  rotations: int = 1) -> PairPrediction:
    """Predict L and the edge weight at each point's k nearest neighbours, and every inverse
    mass.

    Parameters
    ----------
    model
        From `load_model`.
    points
        [n, 3] in the normalized frame of the supervision shards (unit bounding sphere about
        the bounding-box centre).
    k
        Pairs per point; the model's `k_pairs` (its training KNN size) when None.
    rotations
        The mean of the predictions for the points turned by this many evenly spaced angles
        about the up (z) axis. The true operator does not change under a rotation and the
        network was trained on rotated shapes (`Augmentation.rotate_up`), so each turn is an
        equally good guess, and their mean has less of the network's error.

    L at (i, knn[i, s]) is exactly equal for (i, j) and (j, i) when both are listed.
    """
    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be [n, 3], got shape {points.shape}")
    if rotations < 1:
        raise ValueError(f"rotations must be at least 1, got {rotations}")
    knn = knn_pairs(points, model.config.k_pairs if k is None else k)
    device = next(model.parameters()).device
    model.eval()
    offsets = torch.tensor([0, len(points)], device=device)
    rows = torch.arange(len(points), device=device)
    pairs = torch.from_numpy(knn).to(device)
    outputs = [model(torch.from_numpy(turn_about_up(points, 2 * np.pi * r / rotations))
                     .to(device), offsets, rows, pairs) for r in range(rotations)]

    def mean(field: str) -> np.ndarray | None:
        values = [getattr(out, field) for out in outputs]
        if values[0] is None:
            return None
        return torch.stack(values).mean(dim=0).cpu().numpy().astype(np.float32)

    return PairPrediction(knn, mean("L"), mean("W"), mean("inv_mass"), mean("phi"))


def assemble_prediction(n: int, prediction: PairPrediction, settings: InferenceSettings
                        ) -> sp.csr_matrix:
    """The sparse L of a prediction under the inference settings (a model without edge
    weights has neither a threshold nor a forest floor)."""
    if prediction.W is None:
        return assemble_laplacian(n, prediction.knn, prediction.L, settings.rule)
    return assemble_laplacian(n, prediction.knn, prediction.L, settings.rule, prediction.W,
                              settings.edge_threshold, prediction.phi, settings.forest_floor)


def learned_energy(model: LaplacianNet, points: np.ndarray, settings: InferenceSettings,
                   eps: float) -> sp.csr_matrix:
    """A = L M^-1 L + eps I from the network's prediction for normalized points."""
    return prediction_energy(predict_pairs(model, points, rotations=settings.rotations),
                             settings, eps)


def prediction_energy(prediction: PairPrediction, settings: InferenceSettings,
                      eps: float) -> sp.csr_matrix:
    """A = L M^-1 L + eps I from one prediction, so that several settings can share it."""
    return energy_matrix(assemble_prediction(len(prediction.inv_mass), prediction, settings),
                         prediction.inv_mass, eps)
