"""The carving classifier: an MLP from a Delaunay tet's features to the logit that it lies
inside the shape, with the feature standardization it was trained under, and its weights-only
checkpoint files (written by `train carving`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipelines.carving.config import CarvingModelConfig
from pipelines.carving.features import N_FEATURES
from pipelines.checkpoint_files import CheckpointKind, load_state, save_state

CARVING_KIND = CheckpointKind("carving-classifier", "`train carving`",
                              {"format": 1, "kind": "carving"})


class CarvingNet(nn.Module):
    """Standardize the features (`set_standardization`), then an MLP to one logit per tet."""

    def __init__(self, config: CarvingModelConfig) -> None:
        super().__init__()
        self.config = config
        self.register_buffer("mean", torch.zeros(N_FEATURES))
        self.register_buffer("std", torch.ones(N_FEATURES))
        blocks: list[nn.Module] = []
        width = N_FEATURES
        for _ in range(config.layers):
            blocks += [nn.Linear(width, config.hidden), nn.GELU()]
            width = config.hidden
        self.mlp = nn.Sequential(*blocks, nn.Linear(width, 1))

    def set_standardization(self, features: torch.Tensor) -> None:
        """Centre and scale the inputs by the mean and spread of the training features."""
        self.mean.copy_(features.mean(dim=0))
        self.std.copy_(features.std(dim=0).clamp_min(1e-6))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp((features - self.mean) / self.std).squeeze(-1)


@torch.no_grad()
def inside_probability(model: CarvingNet, features: np.ndarray) -> np.ndarray:
    """The classifier's probability [m] that each tet lies inside."""
    model.eval()
    logits = model(torch.from_numpy(np.ascontiguousarray(features, dtype=np.float32)))
    return torch.sigmoid(logits).numpy()


def save_carving_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write `state` with the kind's markers atomically (temporary name, then rename)."""
    save_state(path, state, CARVING_KIND)


def load_carving_checkpoint(path: Path) -> dict[str, Any]:
    """Read a carving checkpoint weights-only; a one-line ValueError for anything else."""
    return load_state(path, CARVING_KIND)


def load_carving(path: Path) -> CarvingNet:
    """The classifier of a `train carving` checkpoint, in eval mode."""
    state = load_carving_checkpoint(path)
    model = CarvingNet(CarvingModelConfig.from_dict(json.loads(state["model_config"])))
    model.load_state_dict(state["model"])
    return model.eval()
